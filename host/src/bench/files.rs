//! The files a benchmark run writes from its [`Results`]: `results.json`, `results.csv`
//! and `summary.md` (tables laid out like the paper's Tables 1 and 2, then the paired
//! comparisons, the other metrics, the transits, the categories and the cost).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use hestia_sim::recon::F_DISTANCES_M;

use super::report::{
    CHECKPOINTS, EpisodeRecord, FINAL_VIEW, FLOWN_BUDGETS_M, Metric, PlannerSummary, ReconMetric,
    Results,
};
use super::stats::Paired;
use super::summary::{SummaryContext, summarise};

/// Writes `results.json`.
pub fn write_json(results: &Results, dir: &Path) -> Result<()> {
    let path = dir.join("results.json");
    let text = serde_json::to_string_pretty(results)?;
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
}

fn opt(x: Option<f32>, digits: usize) -> String {
    x.map(|c| format!("{c:.digits$}")).unwrap_or_default()
}

/// Writes `results.csv`: one row per episode and view (an episode without views gets
/// one row); `f_5cm`, `f_2cm` only on the views the reconstruction was scored after.
pub fn write_csv(results: &Results, dir: &Path) -> Result<()> {
    let mut s = String::from(
        "mesh,category,tx,ty,planner,repetition,view,cr,cr_1m,face_cr,point_cr,plan_ms,x,y,z,yaw,pitch,repeat,fallback,guarded,route_m,crossings,closest_m,crash,f_5cm,f_2cm,cd_cm,failure\n",
    );
    for e in &results.episodes {
        let head = format!(
            "{},{},{},{},{},{}",
            csv_field(&e.mesh),
            csv_field(&e.category),
            e.position[0],
            e.position[1],
            e.planner,
            e.repetition
        );
        let cd = opt(e.chamfer.map(|c| c.cd_cm), 3);
        let fail = csv_field(e.failure.as_deref().unwrap_or(""));
        if e.views.is_empty() {
            writeln!(s, "{head},,,,,,,,,,,,,,,,,,,,,{cd},{fail}")?;
        }
        for v in &e.views {
            let p = v.pose;
            writeln!(
                s,
                "{head},{},{},{:.4},{:.4},{:.4},{:.3},{:.3},{:.3},{:.3},{:.4},{:.4},{},{},{},{:.3},{},{},{},{},{},{cd},{fail}",
                v.view,
                opt(v.cr, 4),
                v.cr_1m,
                v.face_cr,
                v.point_cr,
                v.plan_ms,
                p[0],
                p[1],
                p[2],
                p[3],
                p[4],
                u8::from(v.repeat),
                u8::from(v.fallback),
                u8::from(v.guarded),
                v.route_m,
                v.crossings,
                opt(v.closest_m, 3),
                u8::from(v.crash),
                opt(f_at(v, F_DISTANCES_M[0]), 3),
                opt(f_at(v, F_DISTANCES_M[1]), 3)
            )?;
        }
    }
    let path = dir.join("results.csv");
    std::fs::write(&path, s).with_context(|| format!("writing {}", path.display()))
}

/// The reconstruction's F-score at `d_m` after view `v`, where it was scored.
fn f_at(v: &hestia_sim::episode::ViewRecord, d_m: f32) -> Option<f32> {
    v.recon.as_ref()?.at(d_m).map(|s| s.f)
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn fmt(x: Option<&f64>) -> String {
    match x {
        Some(x) if x.is_finite() => format!("{x:.1}"),
        _ => "-".into(),
    }
}

fn fmt_pair(p: Option<&Paired>) -> String {
    match p {
        Some(p) => format!(
            "{:+.2} [{:+.2}, {:+.2}]{}",
            p.mean_diff,
            p.ci95[0],
            p.ci95[1],
            if p.separates() { " *" } else { "" }
        ),
        None => "-".into(),
    }
}

/// Writes `summary.md`: Table 1 (CR / CD / AUC per object position and overall),
/// Table 2 (CR at 5, 15 and 30 views), the paired differences against the baseline,
/// the other metrics, the categories, and the cost.
pub fn write_markdown(results: &Results, dir: &Path) -> Result<()> {
    let mut s = String::new();
    let v = results.views;
    let f = FINAL_VIEW.min(v);
    let checkpoints: Vec<usize> = CHECKPOINTS.into_iter().filter(|&n| n <= v).collect();
    write_header(&mut s, results)?;
    write_table1(&mut s, results, f)?;
    write_table2(&mut s, results, &checkpoints, f)?;
    write_paired(&mut s, results, &checkpoints)?;
    write_recon(&mut s, results, &checkpoints)?;
    write_other_metrics(&mut s, results, f)?;
    write_transits(&mut s, results)?;
    write_categories(&mut s, results, &checkpoints)?;
    write_cost(&mut s, results)?;
    write_failures(&mut s, results)?;
    let path = dir.join("summary.md");
    std::fs::write(&path, s).with_context(|| format!("writing {}", path.display()))
}

/// The title, the command, the run's settings and the meshes left out of the means.
fn write_header(s: &mut String, results: &Results) -> std::fmt::Result {
    writeln!(s, "# Benchmark summary\n")?;
    writeln!(s, "Command: `{}`  ", results.command)?;
    writeln!(
        s,
        "Seed {}, {} views, {} repetitions, {} episodes, wall time {:.0} s, the planner's \
         camera `{}`. CR is the headline coverage on the {} m evaluation grid (z >= 1 m); \
         `cr_1m` is the paper's 1 m grid. Means are per mesh first, then over meshes.\n",
        results.seed,
        results.views,
        results.seeds,
        results.episodes.len(),
        results.wall_s,
        results.camera,
        results.eval_resolution
    )?;
    if !results.excluded.is_empty() {
        writeln!(
            s,
            "**Left out of every mean** (no evaluation cell at or above 1 m): {}.\n",
            results.excluded.join(", ")
        )?;
    }
    Ok(())
}

/// Table 1: CR / CD / AUC at `f` views, per object position (in the order they first
/// appear) and overall.
fn write_table1(s: &mut String, results: &Results, f: usize) -> std::fmt::Result {
    let ctx = SummaryContext {
        views: results.views,
        ceilings: &results.ceilings,
        excluded: &results.excluded,
    };
    let mut positions: Vec<[f32; 2]> = Vec::new();
    for e in &results.episodes {
        if !positions.contains(&e.position) {
            positions.push(e.position);
        }
    }
    writeln!(
        s,
        "## Table 1: CR (%) / CD (cm) / AUC (%) at {f} views, per object position\n"
    )?;
    write!(s, "| planner |")?;
    for p in &positions {
        write!(s, " ({}, {}) |", p[0], p[1])?;
    }
    writeln!(s, " overall |")?;
    writeln!(s, "|---|{}---|", "---|".repeat(positions.len()))?;
    let t1 = |m: &PlannerSummary| {
        format!(
            "{} / {} / {}",
            fmt(m.values.get(&format!("cr@{f}"))),
            fmt(m.values.get(&format!("cd_cm@{f}"))),
            fmt(m.values.get(&format!("auc@{f}")))
        )
    };
    for planner in results.summary.keys() {
        write!(s, "| {planner} |")?;
        for p in &positions {
            let eps: Vec<&EpisodeRecord> = results
                .episodes
                .iter()
                .filter(|e| &e.planner == planner && e.position == *p)
                .collect();
            write!(s, " {} |", t1(&summarise(&eps, &ctx)))?;
        }
        writeln!(s, " {} |", t1(&results.summary[planner]))?;
    }
    Ok(())
}

/// Table 2: CR at each checkpoint, the ceiling, and the CR of the ceiling at `f` views.
fn write_table2(
    s: &mut String,
    results: &Results,
    checkpoints: &[usize],
    f: usize,
) -> std::fmt::Result {
    writeln!(s, "\n## Table 2: CR (%) with limited acquisitions\n")?;
    write!(s, "| planner |")?;
    for n in checkpoints {
        write!(s, " {n} views |")?;
    }
    writeln!(s, " ceiling | CR of ceiling at {f} |")?;
    writeln!(s, "|---|{}---|---|", "---|".repeat(checkpoints.len()))?;
    for (planner, m) in &results.summary {
        write!(s, "| {planner} |")?;
        for n in checkpoints {
            write!(s, " {} |", fmt(m.values.get(&format!("cr@{n}"))))?;
        }
        writeln!(
            s,
            " {} | {} |",
            fmt(m.values.get("ceiling_cr")),
            fmt(m.values.get(&format!("cr_of_ceiling@{f}")))
        )?;
    }
    Ok(())
}

/// One table per coverage metric: the paired difference against the baseline at each
/// checkpoint.
fn write_paired(s: &mut String, results: &Results, checkpoints: &[usize]) -> std::fmt::Result {
    for (title, metric) in [
        ("Headline CR", Metric::Cr),
        ("CR at 1 m", Metric::Cr1m),
        ("Face CR", Metric::FaceCr),
        ("Point CR", Metric::PointCr),
    ] {
        writeln!(
            s,
            "\n## {title}: paired difference against `{}` (points; 95% bootstrap interval over meshes; * = excludes 0)\n",
            results.baseline
        )?;
        write!(s, "| planner |")?;
        for n in checkpoints {
            write!(s, " {n} views |")?;
        }
        writeln!(s, "\n|---|{}", "---|".repeat(checkpoints.len()))?;
        for (planner, pairs) in &results.paired {
            write!(s, "| {planner} |")?;
            for n in checkpoints {
                write!(
                    s,
                    " {} |",
                    fmt_pair(pairs.get(&format!("{}@{n}", metric.key())))
                )?;
            }
            writeln!(s)?;
        }
    }
    Ok(())
}

/// The reconstruction's F-score (and precision / recall) at each distance and
/// checkpoint, then the F-scores' paired differences against the baseline; nothing
/// without a reconstruction.
fn write_recon(s: &mut String, results: &Results, checkpoints: &[usize]) -> std::fmt::Result {
    let Some(voxel) = results.recon_voxel_m else {
        return Ok(());
    };
    writeln!(
        s,
        "\n## Reconstruction: F-score (%) of the TSDF mesh of the captures against the truth above 1 m\n\n\
         TSDF of the planner's frames, {:.1} cm voxels, surface nets; precision P (share of the \
         mesh within d of the truth) / recall R (share of the truth within d of the mesh), F = 2PR/(P+R).\n",
        voxel * 100.0
    )?;
    write!(s, "| planner |")?;
    for d in F_DISTANCES_M {
        for n in checkpoints {
            write!(s, " F {:.0} cm, {n} views |", d * 100.0)?;
        }
    }
    if let Some(&n) = checkpoints.last() {
        for d in F_DISTANCES_M {
            write!(s, " P / R {:.0} cm, {n} views |", d * 100.0)?;
        }
    }
    let cols = F_DISTANCES_M.len() * (checkpoints.len() + usize::from(!checkpoints.is_empty()));
    writeln!(s, "\n|---|{}", "---|".repeat(cols))?;
    for (planner, m) in &results.summary {
        write!(s, "| {planner} |")?;
        for d in F_DISTANCES_M {
            for n in checkpoints {
                let k = format!("{}@{n}", ReconMetric::F.key(d));
                write!(s, " {} |", fmt(m.values.get(&k)))?;
            }
        }
        if let Some(&n) = checkpoints.last() {
            for d in F_DISTANCES_M {
                let g = |r: ReconMetric| fmt(m.values.get(&format!("{}@{n}", r.key(d))));
                write!(
                    s,
                    " {} / {} |",
                    g(ReconMetric::Precision),
                    g(ReconMetric::Recall)
                )?;
            }
        }
        writeln!(s)?;
    }
    writeln!(
        s,
        "\n## Reconstruction F-score: paired difference against `{}` (points; 95% bootstrap interval over meshes; * = excludes 0)\n",
        results.baseline
    )?;
    write!(s, "| planner |")?;
    for d in F_DISTANCES_M {
        for n in checkpoints {
            write!(s, " F {:.0} cm, {n} views |", d * 100.0)?;
        }
    }
    writeln!(
        s,
        "\n|---|{}",
        "---|".repeat(F_DISTANCES_M.len() * checkpoints.len())
    )?;
    for (planner, pairs) in &results.paired {
        write!(s, "| {planner} |")?;
        for d in F_DISTANCES_M {
            for n in checkpoints {
                let k = format!("{}@{n}", ReconMetric::F.key(d));
                write!(s, " {} |", fmt_pair(pairs.get(&k)))?;
            }
        }
        writeln!(s)?;
    }
    Ok(())
}

/// The secondary metrics at `f` views, view flags, planning time and failures.
fn write_other_metrics(s: &mut String, results: &Results, f: usize) -> std::fmt::Result {
    writeln!(s, "\n## Other metrics\n")?;
    writeln!(
        s,
        "| planner | CR 1 m at {f} | face CR at {f} | point CR at {f} | CD acc / comp (cm) | repeat views (%) | fallback views (%) | guarded views (%) | stall views (%) | look-around views (%) | plan ms median / p99 | episodes | failures |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )?;
    for (planner, m) in &results.summary {
        let g = |k: &str| fmt(m.values.get(k));
        writeln!(
            s,
            "| {planner} | {} | {} | {} | {} / {} | {} | {} | {} | {} | {} | {} / {} | {} | {} |",
            g(&format!("cr_1m@{f}")),
            g(&format!("face_cr@{f}")),
            g(&format!("point_cr@{f}")),
            g(&format!("cd_acc_cm@{f}")),
            g(&format!("cd_comp_cm@{f}")),
            g("repeat_views"),
            g("fallback_views"),
            g("guarded_views"),
            g("stall_views"),
            g("look_around_views"),
            g("plan_ms_median"),
            g("plan_ms_p99"),
            m.episodes,
            m.failures
        )?;
    }
    Ok(())
}

/// The transits: crossings, crashes, closest approaches, metres flown, headline CR at
/// each metres-flown budget, then its paired difference against the baseline.
fn write_transits(s: &mut String, results: &Results) -> std::fmt::Result {
    writeln!(
        s,
        "\n## Transits (routes flown between views, checked against the ground-truth mesh)\n"
    )?;
    write!(
        s,
        "| planner | transits crossing the object (n / %) | episodes with a crossing | episodes with a crash | straight lines view to view through the object (n) | closest approach min / median (m) | metres flown per episode (95% interval) |"
    )?;
    for b in FLOWN_BUDGETS_M {
        write!(s, " CR at {b} m |")?;
    }
    writeln!(
        s,
        "\n|---|---|---|---|---|---|---|{}",
        "---|".repeat(FLOWN_BUDGETS_M.len())
    )?;
    for (planner, m) in &results.summary {
        let g = |k: &str| fmt(m.values.get(k));
        let count = |k: &str| m.values.get(k).map_or("-".into(), |x| format!("{x:.0}"));
        let metres = |k: &str| m.values.get(k).map_or("-".into(), |x| format!("{x:.2}"));
        write!(
            s,
            "| {planner} | {} / {} | {} | {} | {} | {} / {} | {} ± {} |",
            count("crossing_transits"),
            g("crossing_transits_pct"),
            count("crossing_episodes"),
            count("crash_episodes"),
            count("straight_crossings"),
            metres("closest_m_min"),
            metres("closest_m_median"),
            g("flown_m"),
            g("flown_m_ci95"),
        )?;
        for b in FLOWN_BUDGETS_M {
            write!(s, " {} |", g(&format!("cr@{b}m")))?;
        }
        writeln!(s)?;
    }
    writeln!(
        s,
        "\nCR at B m: the headline CR of the last view reached within B metres flown (an \
         episode that never flies B metres counts its final CR). A crash: a route closer to \
         the surface than the vehicle's body radius.\n"
    )?;
    writeln!(
        s,
        "## Headline CR at a metres-flown budget: paired difference against `{}` (points; metres for metres flown; 95% bootstrap interval over meshes; * = excludes 0)\n",
        results.baseline
    )?;
    write!(s, "| planner |")?;
    for b in FLOWN_BUDGETS_M {
        write!(s, " {b} m |")?;
    }
    writeln!(
        s,
        " metres flown |\n|---|{}---|",
        "---|".repeat(FLOWN_BUDGETS_M.len())
    )?;
    for (planner, pairs) in &results.paired {
        write!(s, "| {planner} |")?;
        for b in FLOWN_BUDGETS_M {
            write!(s, " {} |", fmt_pair(pairs.get(&format!("cr@{b}m"))))?;
        }
        writeln!(s, " {} |", fmt_pair(pairs.get("flown_m")))?;
    }
    Ok(())
}

/// Headline CR at each checkpoint, per category and planner.
fn write_categories(s: &mut String, results: &Results, checkpoints: &[usize]) -> std::fmt::Result {
    writeln!(s, "\n## Headline CR (%) per category\n")?;
    write!(s, "| category | planner |")?;
    for n in checkpoints {
        write!(s, " {n} views |")?;
    }
    writeln!(s, "\n|---|---|{}", "---|".repeat(checkpoints.len()))?;
    for (cat, planners) in &results.categories {
        for (planner, m) in planners {
            write!(s, "| {cat} | {planner} |")?;
            for n in checkpoints {
                write!(s, " {} |", fmt(m.values.get(&format!("cr@{n}"))))?;
            }
            writeln!(s)?;
        }
    }
    Ok(())
}

/// The mean cost per episode and per computed ceiling.
fn write_cost(s: &mut String, results: &Results) -> std::fmt::Result {
    let c = &results.cost;
    writeln!(
        s,
        "\n## Cost\n\nPer episode, mean (s): render {:.2}, fusion {:.2}, metrics {:.2}, \
         Chamfer {:.2}, reconstruction {:.2}, planning {:.2}, whole episode {:.2}. One \
         placement's ceiling: {:.1} s ({} of {} computed, the rest cached).",
        c.render_s,
        c.fusion_s,
        c.metrics_s,
        c.chamfer_s,
        c.recon_s,
        c.plan_s,
        c.episode_s,
        c.ceiling_s,
        results.ceilings.iter().filter(|c| !c.cached).count(),
        results.ceilings.len()
    )
}

/// The failed episodes, if any, with their reasons.
fn write_failures(s: &mut String, results: &Results) -> std::fmt::Result {
    let failures: Vec<&EpisodeRecord> = results
        .episodes
        .iter()
        .filter(|e| e.failure.is_some())
        .collect();
    if failures.is_empty() {
        return Ok(());
    }
    writeln!(s, "\n## Failed episodes (held at their last view)\n")?;
    for e in failures {
        writeln!(
            s,
            "- {} at ({}, {}) with {} (repetition {}), {} views: {}",
            e.mesh,
            e.position[0],
            e.position[1],
            e.planner,
            e.repetition,
            e.views.len(),
            e.failure.as_deref().unwrap_or("")
        )?;
    }
    Ok(())
}
