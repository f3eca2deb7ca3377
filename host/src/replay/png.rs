//! `hestia replay --png DIR`: per view, the grid from above and from the side (occupied
//! voxels red to green as their faces are seen, unknown grey), the camera path and the
//! next viewpoint; and `coverage.png`, the onboard coverage per view (with the vehicle's
//! ground truth when `hestia sitl --record` left it beside the recording).

use std::path::Path;

use anyhow::{Context, Result};
use hestia_firmware::config::Config;
use hestia_firmware::planners::G;
use hestia_firmware::recorder::schema::GRID_CELL;
use hestia_train::plot::{Drawn, Picture, labelled_line, legend, register_font, write_png};
use plotters::prelude::*;

use super::engine::{Replay, ReplayedView};

/// The ground truth `hestia sitl --record` writes beside a recording.
pub fn truth_path(recording: &Path) -> std::path::PathBuf {
    recording.with_extension("truth.json")
}

fn cell(grid: &[u8], x: usize, y: usize, z: usize) -> (u8, u8) {
    let at = ((z * G + y) * G + x) * GRID_CELL;
    grid.get(at..at + 2).map_or((0, 0), |c| (c[0], c[1]))
}

/// The colour of the first voxel met along a line of sight through `cells`.
fn seen_colour(cells: impl Iterator<Item = (u8, u8)>) -> RGBColor {
    let mut unknown = false;
    for (state, faces) in cells {
        match state {
            3 => {
                let seen = f64::from(faces.count_ones()) / 6.0;
                return RGBColor((255.0 * (1.0 - seen)) as u8, (200.0 * seen) as u8 + 40, 40);
            }
            0 => unknown = true,
            _ => {}
        }
    }
    if unknown {
        RGBColor(150, 150, 150)
    } else {
        WHITE
    }
}

/// Which two axes a panel shows, and the one it looks along (from its high end down).
#[derive(Clone, Copy)]
struct Panel {
    title: &'static str,
    across: usize,
    up: usize,
    along: usize,
}

const TOP: Panel = Panel {
    title: "from above (x east, y north)",
    across: 0,
    up: 1,
    along: 2,
};
const SIDE: Panel = Panel {
    title: "from the south (x east, z up)",
    across: 0,
    up: 2,
    along: 1,
};

fn draw_panel(
    area: &Picture<'_>,
    p: Panel,
    v: &ReplayedView,
    path: &[[f32; 3]],
    cfg: &Config,
) -> Drawn {
    let b = cfg.scene.bounds;
    let (lo, hi) = ([b.min.x, b.min.y, b.min.z], [b.max.x, b.max.y, b.max.z]);
    let pad = 3.0;
    let mut chart = ChartBuilder::on(area)
        .caption(p.title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(36)
        .build_cartesian_2d(
            lo[p.across] - pad..hi[p.across] + pad,
            lo[p.up].min(0.0) - 0.5..hi[p.up] + pad,
        )?;
    chart.configure_mesh().draw()?;
    let size = [
        (hi[0] - lo[0]) / G as f32,
        (hi[1] - lo[1]) / G as f32,
        (hi[2] - lo[2]) / G as f32,
    ];
    let mut rects = Vec::with_capacity(G * G);
    for i in 0..G {
        for j in 0..G {
            // Looking down the `along` axis from its far end.
            let colour = seen_colour((0..G).rev().map(|k| {
                let mut at = [0; 3];
                at[p.across] = i;
                at[p.up] = j;
                at[p.along] = if p.along == 2 { k } else { G - 1 - k };
                cell(&v.grid, at[0], at[1], at[2])
            }));
            let x0 = lo[p.across] + i as f32 * size[p.across];
            let y0 = lo[p.up] + j as f32 * size[p.up];
            rects.push(Rectangle::new(
                [(x0, y0), (x0 + size[p.across], y0 + size[p.up])],
                colour.filled(),
            ));
        }
    }
    chart.draw_series(rects)?;
    let xy = |q: &[f32; 3]| (q[p.across], q[p.up]);
    chart.draw_series(LineSeries::new(path.iter().map(xy), BLACK.stroke_width(2)))?;
    chart.draw_series(path.iter().map(|q| Circle::new(xy(q), 3, BLACK.filled())))?;
    let next = v
        .replayed
        .as_ref()
        .or(v.flown.as_ref())
        .and_then(|r| r.chosen);
    if let Some(c) = next {
        let blue = RGBColor(20, 90, 230);
        chart.draw_series(LineSeries::new(
            [xy(&c.position), xy(&c.look_at)],
            blue.stroke_width(1),
        ))?;
        chart.draw_series(std::iter::once(TriangleMarker::new(
            xy(&c.position),
            7,
            blue.filled(),
        )))?;
    }
    Ok(())
}

fn view_picture(v: &ReplayedView, path: &[[f32; 3]], cfg: &Config, file: &Path) -> Result<()> {
    write_png(file, (1100, 560), |root| view_panels(root, v, path, cfg))?;
    Ok(())
}

fn view_panels(root: &Picture<'_>, v: &ReplayedView, path: &[[f32; 3]], cfg: &Config) -> Drawn {
    let root = root
        .titled(
            &format!(
                "view {}: onboard coverage {:.1}%, {} faces seen (black: camera path, blue: next viewpoint)",
                v.view,
                100.0 * v.coverage_estimate,
                v.faces_seen
            ),
            ("sans-serif", 18),
        )
        ?;
    let (left, right) = root.split_horizontally(550);
    draw_panel(&left, TOP, v, path, cfg)?;
    draw_panel(&right, SIDE, v, path, cfg)
}

/// Per view face coverage from the vehicle's ground truth, when present.
fn ground_truth(recording: &Path) -> Option<Vec<(usize, f32)>> {
    let text = std::fs::read_to_string(truth_path(recording)).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v.get("views")?
        .as_array()?
        .iter()
        .map(|e| {
            Some((
                e.get("view")?.as_u64()? as usize,
                e.get("face_coverage")?.as_f64()? as f32,
            ))
        })
        .collect()
}

fn coverage_plot(r: &Replay, recording: &Path, file: &Path) -> Result<()> {
    write_png(file, (800, 480), |root| coverage_chart(root, r, recording))?;
    Ok(())
}

fn coverage_chart(root: &Picture<'_>, r: &Replay, recording: &Path) -> Drawn {
    let views = r.views.len().max(2);
    let max_faces = r
        .views
        .iter()
        .map(|v| v.faces_seen)
        .max()
        .unwrap_or(1)
        .max(1);
    let mut chart = ChartBuilder::on(root)
        .caption("Coverage per view", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(46)
        .build_cartesian_2d(1f32..views as f32, 0f32..100f32)?;
    chart.configure_mesh().x_desc("view").y_desc("%").draw()?;
    let mut series = vec![
        (
            "onboard: voxels observed".to_string(),
            r.views
                .iter()
                .map(|v| (v.view as f32, 100.0 * v.coverage_estimate))
                .collect::<Vec<_>>(),
            BLUE,
        ),
        (
            format!("onboard: faces seen (of {max_faces})"),
            r.views
                .iter()
                .map(|v| {
                    (
                        v.view as f32,
                        100.0 * v.faces_seen as f32 / max_faces as f32,
                    )
                })
                .collect(),
            RED,
        ),
    ];
    if let Some(truth) = ground_truth(recording) {
        series.push((
            "ground truth: face coverage".to_string(),
            truth
                .into_iter()
                .map(|(v, c)| (v as f32, 100.0 * c))
                .collect(),
            GREEN,
        ));
    }
    for (name, points, colour) in series {
        labelled_line(&mut chart, points, colour, name)?;
    }
    legend(&mut chart)
}

/// Writes `view-NN.png` per view and `coverage.png` into `dir`.
pub fn write(r: &Replay, cfg: &Config, recording: &Path, dir: &Path) -> Result<()> {
    register_font();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut path = Vec::new();
    for v in &r.views {
        path.push(v.pose.position);
        view_picture(v, &path, cfg, &dir.join(format!("view-{:02}.png", v.view)))?;
    }
    coverage_plot(r, recording, &dir.join("coverage.png"))
}
