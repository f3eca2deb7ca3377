//! `cr_curves.png`: mean voxel CR against view index, one line per planner.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Result, anyhow};
use hestia_train::plot::register_font;
use plotters::prelude::*;

use super::report::EpisodeRecord;

/// Mean voxel CR per view index (1-based, index 0 = view 1) for each planner, over the
/// episodes that completed.
pub fn mean_curves(episodes: &[EpisodeRecord], views: usize) -> BTreeMap<String, Vec<f32>> {
    let mut sums: BTreeMap<String, (Vec<f64>, Vec<usize>)> = BTreeMap::new();
    for e in episodes.iter().filter(|e| e.failure.is_none()) {
        let (s, n) = sums
            .entry(e.planner.clone())
            .or_insert_with(|| (vec![0.0; views], vec![0; views]));
        for v in e.views.iter().take(views) {
            s[v.view - 1] += v.voxel_cr as f64;
            n[v.view - 1] += 1;
        }
    }
    sums.into_iter()
        .map(|(k, (s, n))| {
            let curve = s
                .iter()
                .zip(&n)
                .take_while(|(_, c)| **c > 0)
                .map(|(s, c)| (s / *c as f64) as f32)
                .collect();
            (k, curve)
        })
        .collect()
}

/// Draws the curves into `path`.
pub fn write_curves(episodes: &[EpisodeRecord], views: usize, path: &Path) -> Result<()> {
    register_font();
    let curves = mean_curves(episodes, views);
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .caption("Mean voxel coverage ratio", ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(1f32..views.max(2) as f32, 0f32..100f32)
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("view")
        .y_desc("voxel CR (%)")
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    for (i, (name, curve)) in curves.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(
                curve.iter().enumerate().map(|(k, &c)| (k as f32 + 1.0, c)),
                colour.stroke_width(2),
            ))
            .map_err(|e| anyhow!("{e}"))?
            .label(name.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow!("{e}"))
}
