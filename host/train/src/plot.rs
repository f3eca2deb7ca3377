//! The training-curve picture. Drawn without text so it needs no system fonts.

use std::path::Path;

use plotters::prelude::*;

use crate::run::CurveRow;

fn panel(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    xs: &[f64],
    ys: &[f64],
    colour: RGBColor,
) -> Result<(), String> {
    let pts: Vec<(f64, f64)> = xs
        .iter()
        .zip(ys)
        .filter(|(_, y)| y.is_finite())
        .map(|(x, y)| (*x, *y))
        .collect();
    if pts.is_empty() {
        return Ok(());
    }
    let (x0, x1) = (
        pts[0].0,
        pts.last().map_or(1.0, |p| p.0).max(pts[0].0 + 1.0),
    );
    let (mut y0, mut y1) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    if y1 - y0 < 1e-9 {
        y0 -= 0.5;
        y1 += 0.5;
    }
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_labels(0)
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// Writes the PNG: loss against samples (red, top), coverage against samples (blue, bottom).
pub fn plot(path: &Path, rows: &[CurveRow]) -> Result<(), String> {
    let root = BitMapBackend::new(path, (800, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (top, bottom) = root.split_vertically(300);
    let xs: Vec<f64> = rows.iter().map(|r| r.samples as f64).collect();
    panel(
        &top,
        &xs,
        &rows.iter().map(|r| r.loss).collect::<Vec<_>>(),
        RED,
    )?;
    panel(
        &bottom,
        &xs,
        &rows.iter().map(|r| r.coverage).collect::<Vec<_>>(),
        BLUE,
    )?;
    root.present().map_err(|e| e.to_string())
}
