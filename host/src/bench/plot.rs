//! `cr_curves.png`: the mean headline CR against the view index, one line per planner,
//! with its 95% band over meshes (per-mesh means first, as in the summary).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;
use hestia_train::plot::{Drawn, Picture, labelled_line, legend, register_font, write_png};
use plotters::prelude::*;

use super::report::{EpisodeRecord, Metric, Results};
use super::stats;

/// A planner's curve: per view (index 0 = view 1), the mean over meshes and the band's
/// half width.
pub type Curve = Vec<(f64, f64)>;

/// Curves of the headline CR per planner, over the counted episodes (failed ones held
/// at their last view).
pub fn mean_curves(results: &Results) -> BTreeMap<String, Curve> {
    let mut by: BTreeMap<&str, Vec<&EpisodeRecord>> = BTreeMap::new();
    for e in &results.episodes {
        if !e.views.is_empty() && !results.excluded.contains(&e.mesh) {
            by.entry(e.planner.as_str()).or_default().push(e);
        }
    }
    by.into_iter()
        .map(|(planner, eps)| {
            let curve = (1..=results.views)
                .map_while(|n| {
                    let per_mesh = stats::per_mesh(eps.iter().filter_map(|e| {
                        e.at(Metric::Cr, n, results.views)
                            .map(|v| (e.mesh.as_str(), f64::from(v)))
                    }));
                    stats::mean_band(&per_mesh.into_values().collect::<Vec<_>>())
                })
                .collect();
            (planner.to_string(), curve)
        })
        .collect()
}

/// Draws the curves into `path`.
pub fn write_curves(results: &Results, path: &Path) -> Result<()> {
    register_font();
    let curves = mean_curves(results);
    let lo = curves
        .values()
        .flat_map(|c| c.iter().map(|(m, w)| m - w))
        .fold(100.0f64, f64::min);
    let y0 = ((lo / 10.0).floor() * 10.0).clamp(0.0, 90.0) as f32;
    write_png(path, (900, 600), |root| {
        draw_curves(root, results, &curves, y0)
    })?;
    Ok(())
}

fn draw_curves(
    root: &Picture<'_>,
    results: &Results,
    curves: &BTreeMap<String, Curve>,
    y0: f32,
) -> Drawn {
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!(
                "Coverage ratio on the {} m evaluation grid (95% band over meshes)",
                results.eval_resolution
            ),
            ("sans-serif", 22),
        )
        .margin(16)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(1f32..results.views.max(2) as f32, y0..100f32)?;
    chart
        .configure_mesh()
        .x_desc("view")
        .y_desc("CR (%)")
        .draw()?;
    for (i, (name, curve)) in curves.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        let at = |k: usize| k as f32 + 1.0;
        let band: Vec<(f32, f32)> = curve
            .iter()
            .enumerate()
            .map(|(k, (m, w))| (at(k), (m + w) as f32))
            .chain(
                curve
                    .iter()
                    .enumerate()
                    .rev()
                    .map(|(k, (m, w))| (at(k), (m - w) as f32)),
            )
            .collect();
        chart.draw_series(std::iter::once(Polygon::new(
            band,
            colour.mix(0.2).filled(),
        )))?;
        let mean = curve
            .iter()
            .enumerate()
            .map(|(k, (m, _))| (at(k), *m as f32));
        labelled_line(&mut chart, mean, colour, name.clone())?;
    }
    legend(&mut chart)
}
