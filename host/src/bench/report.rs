//! The benchmark's records and the files written from them: `results.json`,
//! `results.csv` and `summary.md` (tables laid out like the paper's Tables 1 and 2).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use hestia_sim::episode::ViewRecord;
use serde::{Deserialize, Serialize};

/// One (mesh, position, planner) episode.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EpisodeRecord {
    /// Mesh name.
    pub mesh: String,
    /// Dataset category.
    pub category: String,
    /// Object position `(tx, ty)`.
    pub position: [f32; 2],
    /// Planner name.
    pub planner: String,
    /// Views in order.
    pub views: Vec<ViewRecord>,
    /// Chamfer distance at the last view, cm.
    pub cd_cm: Option<f32>,
    /// Why the episode failed, if it did.
    pub failure: Option<String>,
    /// Wall time of the episode, s.
    pub wall_s: f64,
}

impl EpisodeRecord {
    /// A failed episode with no views.
    pub fn failed(
        mesh: &str,
        category: &str,
        position: [f32; 2],
        planner: &str,
        why: String,
    ) -> Self {
        Self {
            mesh: mesh.into(),
            category: category.into(),
            position,
            planner: planner.into(),
            views: Vec::new(),
            cd_cm: None,
            failure: Some(why),
            wall_s: 0.0,
        }
    }

    /// Voxel CR after `n` views (the last one if the episode is shorter).
    pub fn cr_at(&self, n: usize) -> Option<f32> {
        self.views
            .get(n.min(self.views.len()).checked_sub(1)?)
            .map(|v| v.voxel_cr)
    }

    /// AUC over views 1..n: mean voxel CR, percent.
    pub fn auc(&self, n: usize) -> Option<f32> {
        let k = n.min(self.views.len());
        (k > 0).then(|| self.views[..k].iter().map(|v| v.voxel_cr).sum::<f32>() / k as f32)
    }
}

/// The per-planner summary, with exactly the keys the issue fixes.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PlannerSummary {
    #[serde(rename = "cr@5")]
    pub cr5: f32,
    #[serde(rename = "cr@15")]
    pub cr15: f32,
    #[serde(rename = "cr@30")]
    pub cr30: f32,
    #[serde(rename = "face_cr@30")]
    pub face_cr30: f32,
    #[serde(rename = "point_cr@30")]
    pub point_cr30: f32,
    #[serde(rename = "auc@30")]
    pub auc30: f32,
    #[serde(rename = "cd_cm@30")]
    pub cd_cm30: f32,
    pub plan_ms_median: f64,
    pub plan_ms_p99: f64,
    pub episodes: usize,
    pub failures: usize,
}

/// The whole `results.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Results {
    /// The command line that produced the file.
    pub command: String,
    /// Seed of the run.
    pub seed: u64,
    /// Views per episode.
    pub views: usize,
    /// Wall time of the whole run, s.
    pub wall_s: f64,
    /// Every episode.
    pub episodes: Vec<EpisodeRecord>,
    /// Keyed by planner.
    pub summary: BTreeMap<String, PlannerSummary>,
}

fn mean(xs: impl Iterator<Item = f32>) -> f32 {
    let (s, n) = xs.fold((0.0f64, 0usize), |(s, n), x| (s + x as f64, n + 1));
    if n == 0 {
        f32::NAN
    } else {
        (s / n as f64) as f32
    }
}

/// The `q`-quantile (nearest rank) of `xs`, NaN when empty.
pub fn quantile(xs: &mut [f64], q: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    xs.sort_by(f64::total_cmp);
    let rank = ((q * xs.len() as f64).ceil() as usize).clamp(1, xs.len());
    xs[rank - 1]
}

/// Summary of one planner's episodes. Means are over the episodes that completed; the
/// failed ones are counted in `failures`.
pub fn summarise(episodes: &[&EpisodeRecord], views: usize) -> PlannerSummary {
    let ok: Vec<&EpisodeRecord> = episodes
        .iter()
        .copied()
        .filter(|e| e.failure.is_none())
        .collect();
    let at = |n: usize| mean(ok.iter().filter_map(|e| e.cr_at(n)));
    let last = |f: fn(&ViewRecord) -> f32| mean(ok.iter().filter_map(|e| e.views.last().map(f)));
    let mut plan: Vec<f64> = ok
        .iter()
        .flat_map(|e| e.views.iter().skip(1).map(|v| v.plan_ms))
        .collect();
    PlannerSummary {
        cr5: at(5),
        cr15: at(15),
        cr30: at(views),
        face_cr30: last(|v| v.face_cr),
        point_cr30: last(|v| v.point_cr),
        auc30: mean(ok.iter().filter_map(|e| e.auc(views))),
        cd_cm30: mean(ok.iter().filter_map(|e| e.cd_cm)),
        plan_ms_median: quantile(&mut plan, 0.5),
        plan_ms_p99: quantile(&mut plan, 0.99),
        episodes: episodes.len(),
        failures: episodes.len() - ok.len(),
    }
}

/// Summaries keyed by planner.
pub fn summarise_all(episodes: &[EpisodeRecord], views: usize) -> BTreeMap<String, PlannerSummary> {
    let mut by: BTreeMap<String, Vec<&EpisodeRecord>> = BTreeMap::new();
    for e in episodes {
        by.entry(e.planner.clone()).or_default().push(e);
    }
    by.into_iter()
        .map(|(k, v)| (k, summarise(&v, views)))
        .collect()
}

/// Writes `results.json`.
pub fn write_json(results: &Results, dir: &Path) -> Result<()> {
    let path = dir.join("results.json");
    let text = serde_json::to_string_pretty(results)?;
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
}

/// Writes `results.csv`: one row per episode and view (failed episodes get one row).
pub fn write_csv(results: &Results, dir: &Path) -> Result<()> {
    let mut s = String::from(
        "mesh,category,tx,ty,planner,view,voxel_cr,face_cr,point_cr,plan_ms,x,y,z,yaw,pitch,cd_cm,failure\n",
    );
    for e in &results.episodes {
        let head = format!(
            "{},{},{},{},{}",
            csv_field(&e.mesh),
            csv_field(&e.category),
            e.position[0],
            e.position[1],
            e.planner
        );
        let cd = e.cd_cm.map(|c| c.to_string()).unwrap_or_default();
        let fail = csv_field(e.failure.as_deref().unwrap_or(""));
        if e.views.is_empty() {
            writeln!(s, "{head},,,,,,,,,,,{cd},{fail}")?;
        }
        for v in &e.views {
            let p = v.pose;
            writeln!(
                s,
                "{head},{},{:.4},{:.4},{:.4},{:.3},{:.3},{:.3},{:.3},{:.4},{:.4},{cd},{fail}",
                v.view, v.voxel_cr, v.face_cr, v.point_cr, v.plan_ms, p[0], p[1], p[2], p[3], p[4]
            )?;
        }
    }
    let path = dir.join("results.csv");
    std::fs::write(&path, s).with_context(|| format!("writing {}", path.display()))
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn fmt(x: f32) -> String {
    if x.is_finite() {
        format!("{x:.1}")
    } else {
        "-".into()
    }
}

/// Writes `summary.md`: Table 1 (CR / CD / AUC per object position and overall) and
/// Table 2 (CR at 5 and 15 views), then the planning-time figures.
pub fn write_markdown(results: &Results, dir: &Path) -> Result<()> {
    let mut s = String::new();
    let v = results.views;
    writeln!(s, "# Benchmark summary\n")?;
    writeln!(s, "Command: `{}`  ", results.command)?;
    writeln!(
        s,
        "Seed {}, {} views, {} episodes, wall time {:.0} s.\n",
        results.seed,
        v,
        results.episodes.len(),
        results.wall_s
    )?;
    let mut positions: Vec<[f32; 2]> = Vec::new();
    for e in &results.episodes {
        if !positions.contains(&e.position) {
            positions.push(e.position);
        }
    }
    writeln!(
        s,
        "## Table 1: CR (%) / CD (cm) / AUC (%) at {v} views, per object position\n"
    )?;
    write!(s, "| planner |")?;
    for p in &positions {
        write!(s, " ({}, {}) |", p[0], p[1])?;
    }
    writeln!(s, " overall |")?;
    writeln!(s, "|---|{}---|", "---|".repeat(positions.len()))?;
    for planner in results.summary.keys() {
        write!(s, "| {planner} |")?;
        for p in &positions {
            let eps: Vec<&EpisodeRecord> = results
                .episodes
                .iter()
                .filter(|e| &e.planner == planner && e.position == *p)
                .collect();
            let m = summarise(&eps, v);
            write!(
                s,
                " {} / {} / {} |",
                fmt(m.cr30),
                fmt(m.cd_cm30),
                fmt(m.auc30)
            )?;
        }
        let m = &results.summary[planner];
        writeln!(
            s,
            " {} / {} / {} |",
            fmt(m.cr30),
            fmt(m.cd_cm30),
            fmt(m.auc30)
        )?;
    }
    writeln!(s, "\n## Table 2: CR (%) with limited acquisitions\n")?;
    writeln!(
        s,
        "| planner | 5 views | 15 views | {v} views |\n|---|---|---|---|"
    )?;
    for (planner, m) in &results.summary {
        writeln!(
            s,
            "| {planner} | {} | {} | {} |",
            fmt(m.cr5),
            fmt(m.cr15),
            fmt(m.cr30)
        )?;
    }
    writeln!(s, "\n## Other metrics at {v} views\n")?;
    writeln!(
        s,
        "| planner | face CR (%) | point CR @0.1 m (%) | plan ms median | plan ms p99 | episodes | failures |\n|---|---|---|---|---|---|---|"
    )?;
    for (planner, m) in &results.summary {
        writeln!(
            s,
            "| {planner} | {} | {} | {:.2} | {:.2} | {} | {} |",
            fmt(m.face_cr30),
            fmt(m.point_cr30),
            m.plan_ms_median,
            m.plan_ms_p99,
            m.episodes,
            m.failures
        )?;
    }
    let failures: Vec<&EpisodeRecord> = results
        .episodes
        .iter()
        .filter(|e| e.failure.is_some())
        .collect();
    if !failures.is_empty() {
        writeln!(s, "\n## Failed episodes (not in the means)\n")?;
        for e in failures {
            writeln!(
                s,
                "- {} at ({}, {}) with {}: {}",
                e.mesh,
                e.position[0],
                e.position[1],
                e.planner,
                e.failure.as_deref().unwrap_or("")
            )?;
        }
    }
    let path = dir.join("summary.md");
    std::fs::write(&path, s).with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(planner: &str, crs: &[f32], failure: Option<&str>) -> EpisodeRecord {
        EpisodeRecord {
            mesh: "m".into(),
            category: "c".into(),
            position: [0.0, 0.0],
            planner: planner.into(),
            views: crs
                .iter()
                .enumerate()
                .map(|(i, &c)| ViewRecord {
                    view: i + 1,
                    voxel_cr: c,
                    face_cr: c,
                    point_cr: c,
                    plan_ms: i as f64,
                    pose: [0.0; 5],
                    collided: false,
                })
                .collect(),
            cd_cm: failure.is_none().then_some(3.0),
            failure: failure.map(Into::into),
            wall_s: 1.0,
        }
    }

    #[test]
    fn summary_reads_cr_at_views_and_excludes_failures() {
        let crs: Vec<f32> = (1..=30).map(|i| i as f32).collect();
        let eps = vec![
            episode("a", &crs, None),
            episode("a", &[], Some("mesh did not load")),
        ];
        let s = summarise_all(&eps, 30);
        let a = &s["a"];
        assert_eq!((a.cr5, a.cr15, a.cr30), (5.0, 15.0, 30.0));
        assert!((a.auc30 - 15.5).abs() < 1e-5);
        assert_eq!((a.episodes, a.failures), (2, 1));
        assert_eq!(a.plan_ms_median, 15.0);
        assert_eq!(a.plan_ms_p99, 29.0);
        // The key names are the contract, checked on a real run's results.json
        // by tests/bench_cli.rs.
    }
}
