//! The benchmark's summary: per planner (and category) means over meshes, the pairing
//! against the baseline, and the cost, from the episodes' records ([`super::report`]).
//!
//! Values at view `n`: an episode that stopped early keeps its last view's value for the
//! views it missed (a failure is counted, never dropped); a view beyond `--views` has no
//! value, and its keys are absent from the summary.
//!
//! Transit safety (`crossing_transits`, `crash_episodes`, `closest_m_min`, ...) counts
//! every episode with views, those on meshes left out of the means included: a route
//! through an object is a fault wherever it happens.

use std::collections::BTreeMap;

use hestia_sim::episode::ViewRecord;
use hestia_sim::recon::F_DISTANCES_M;

use super::report::{
    CHECKPOINTS, CeilingRecord, ChamferRecord, Cost, EpisodeRecord, FINAL_VIEW, FLOWN_BUDGETS_M,
    Metric, PlannerSummary, ReconMetric,
};
use super::stats::{self, Paired};

/// Everything the summary needs besides the episodes.
#[derive(Debug, Clone, Copy)]
pub struct SummaryContext<'a> {
    /// Views per episode.
    pub views: usize,
    /// Ceilings by (mesh, position).
    pub ceilings: &'a [CeilingRecord],
    /// Meshes left out of the means.
    pub excluded: &'a [String],
}

impl SummaryContext<'_> {
    fn ceiling(&self, mesh: &str, pos: [f32; 2]) -> Option<f32> {
        self.ceilings
            .iter()
            .find(|c| c.mesh == mesh && c.position == pos)
            .and_then(|c| c.ceiling.cr)
    }

    fn counted<'e>(&self, eps: &[&'e EpisodeRecord]) -> Vec<&'e EpisodeRecord> {
        eps.iter()
            .copied()
            .filter(|e| !e.views.is_empty() && !self.excluded.contains(&e.mesh))
            .collect()
    }
}

/// Per-mesh means of `f` over the counted episodes.
fn mesh_values<'e>(
    eps: &[&'e EpisodeRecord],
    f: impl Fn(&EpisodeRecord) -> Option<f32>,
) -> BTreeMap<&'e str, f64> {
    stats::per_mesh(
        eps.iter()
            .filter_map(|e| f(e).map(|v| (e.mesh.as_str(), f64::from(v)))),
    )
}

/// The per-mesh values behind every key of the summary at `budget` views, by key.
fn keyed_values<'e>(
    eps: &[&'e EpisodeRecord],
    ctx: &SummaryContext<'_>,
) -> BTreeMap<String, BTreeMap<&'e str, f64>> {
    let v = ctx.views;
    let mut out = BTreeMap::new();
    for n in CHECKPOINTS.into_iter().filter(|&n| n <= v) {
        for m in Metric::ALL {
            out.insert(
                format!("{}@{n}", m.key()),
                mesh_values(eps, |e| e.at(m, n, v)),
            );
        }
        for d in F_DISTANCES_M {
            for m in ReconMetric::ALL {
                out.insert(
                    format!("{}@{n}", m.key(d)),
                    mesh_values(eps, |e| e.recon_at(n, v)?.at(d).map(|s| m.of(s))),
                );
            }
        }
    }
    if FINAL_VIEW <= v {
        let f = FINAL_VIEW;
        let cd =
            |g: fn(&ChamferRecord) -> f32| mesh_values(eps, move |e| e.chamfer.as_ref().map(g));
        out.insert(format!("cd_cm@{f}"), cd(|c| c.cd_cm));
        out.insert(format!("cd_acc_cm@{f}"), cd(|c| c.accuracy_cm));
        out.insert(format!("cd_comp_cm@{f}"), cd(|c| c.completeness_cm));
        out.insert(format!("auc@{f}"), mesh_values(eps, |e| e.auc(f, v)));
        out.insert(
            format!("cr_of_ceiling@{f}"),
            mesh_values(eps, |e| {
                let c = ctx.ceiling(&e.mesh, e.position)?;
                (c > 0.0).then(|| e.at(Metric::Cr, f, v).map(|x| x / c * 100.0))?
            }),
        );
    }
    out.insert(
        "ceiling_cr".into(),
        mesh_values(eps, |e| ctx.ceiling(&e.mesh, e.position)),
    );
    for b in FLOWN_BUDGETS_M {
        out.insert(
            format!("cr@{b}m"),
            mesh_values(eps, |e| e.cr_at_flown(b as f32)),
        );
    }
    out.insert("flown_m".into(), mesh_values(eps, EpisodeRecord::flown_m));
    out.retain(|_, m| !m.is_empty());
    out
}

/// Transit safety over `episodes` (every one with views; the module doc): counts,
/// shares and closest approaches, by key.
fn transit_values(episodes: &[&EpisodeRecord]) -> Vec<(&'static str, Option<f64>)> {
    let eps: Vec<&EpisodeRecord> = episodes
        .iter()
        .copied()
        .filter(|e| !e.views.is_empty())
        .collect();
    let transits: Vec<&ViewRecord> = eps.iter().flat_map(|e| e.planned()).collect();
    let count = |n: usize| Some(n as f64);
    let crossing = transits.iter().filter(|v| v.crossings > 0).count();
    let straight = transits.iter().filter(|v| v.straight_crosses).count();
    let mut closest: Vec<f64> = transits
        .iter()
        .filter_map(|v| v.closest_m.map(f64::from))
        .collect();
    vec![
        ("crossing_transits", count(crossing)),
        (
            "crossing_transits_pct",
            (!transits.is_empty()).then(|| crossing as f64 / transits.len() as f64 * 100.0),
        ),
        (
            "crossing_episodes",
            count(
                eps.iter()
                    .filter(|e| e.views.iter().any(|v| v.crossings > 0))
                    .count(),
            ),
        ),
        (
            "crash_episodes",
            count(
                eps.iter()
                    .filter(|e| e.views.iter().any(|v| v.crash))
                    .count(),
            ),
        ),
        ("straight_crossings", count(straight)),
        ("closest_m_min", stats::quantile(&mut closest, 0.0)),
        ("closest_m_median", stats::quantile(&mut closest, 0.5)),
    ]
}

/// Summary of one planner's episodes.
pub fn summarise(episodes: &[&EpisodeRecord], ctx: &SummaryContext<'_>) -> PlannerSummary {
    let eps = ctx.counted(episodes);
    let keyed = keyed_values(&eps, ctx);
    let flown_band = keyed
        .get("flown_m")
        .and_then(|m| stats::mean_band(&m.values().copied().collect::<Vec<f64>>()));
    let mut values: BTreeMap<String, f64> = keyed
        .into_iter()
        .filter_map(|(k, m)| stats::mean(m.into_values()).map(|x| (k, x)))
        .collect();
    if let Some((_, half)) = flown_band {
        values.insert("flown_m_ci95".into(), half);
    }
    for (k, x) in transit_values(episodes) {
        if let Some(x) = x {
            values.insert(k.into(), x);
        }
    }
    let planned: Vec<&ViewRecord> = eps.iter().flat_map(|e| e.planned()).collect();
    let share = |f: fn(&ViewRecord) -> bool| {
        stats::mean(planned.iter().map(|v| if f(v) { 100.0 } else { 0.0 }))
    };
    let mut plan: Vec<f64> = planned.iter().map(|v| v.plan_ms).collect();
    for (k, x) in [
        ("repeat_views", share(|v| v.repeat)),
        ("fallback_views", share(|v| v.fallback)),
        ("guarded_views", share(|v| v.guarded)),
        ("stall_views", share(|v| v.stalled)),
        ("look_around_views", share(|v| v.look_around)),
        ("plan_ms_median", stats::quantile(&mut plan, 0.5)),
        ("plan_ms_p99", stats::quantile(&mut plan, 0.99)),
    ] {
        if let Some(x) = x {
            values.insert(k.into(), x);
        }
    }
    PlannerSummary {
        values,
        episodes: episodes.len(),
        failures: episodes.iter().filter(|e| e.failure.is_some()).count(),
    }
}

fn by_planner<'e>(
    episodes: impl IntoIterator<Item = &'e EpisodeRecord>,
) -> BTreeMap<&'e str, Vec<&'e EpisodeRecord>> {
    let mut by: BTreeMap<&str, Vec<&EpisodeRecord>> = BTreeMap::new();
    for e in episodes {
        by.entry(e.planner.as_str()).or_default().push(e);
    }
    by
}

fn summarise_by_planner<'e>(
    episodes: impl IntoIterator<Item = &'e EpisodeRecord>,
    ctx: &SummaryContext<'_>,
) -> BTreeMap<String, PlannerSummary> {
    by_planner(episodes)
        .into_iter()
        .map(|(k, v)| (k.to_string(), summarise(&v, ctx)))
        .collect()
}

/// Summaries keyed by planner.
pub fn summarise_all(
    episodes: &[EpisodeRecord],
    ctx: &SummaryContext<'_>,
) -> BTreeMap<String, PlannerSummary> {
    summarise_by_planner(episodes, ctx)
}

/// Summaries keyed by category, then planner.
pub fn summarise_categories(
    episodes: &[EpisodeRecord],
    ctx: &SummaryContext<'_>,
) -> BTreeMap<String, BTreeMap<String, PlannerSummary>> {
    let mut cats: BTreeMap<&str, Vec<&EpisodeRecord>> = BTreeMap::new();
    for e in episodes {
        cats.entry(e.category.as_str()).or_default().push(e);
    }
    cats.into_iter()
        .map(|(c, eps)| (c.to_string(), summarise_by_planner(eps, ctx)))
        .collect()
}

/// Paired comparisons of every planner against `baseline`, for each coverage key at
/// each checkpoint (and CD and AUC at the final view), headline CR at each metres-flown
/// budget, and metres flown.
pub fn pair_all(
    episodes: &[EpisodeRecord],
    ctx: &SummaryContext<'_>,
    baseline: &str,
) -> BTreeMap<String, BTreeMap<String, Paired>> {
    let by = by_planner(episodes);
    let Some(base) = by.get(baseline) else {
        return BTreeMap::new();
    };
    let base = keyed_values(&ctx.counted(base), ctx);
    by.iter()
        .filter(|(p, _)| **p != baseline)
        .map(|(p, eps)| {
            let mine = keyed_values(&ctx.counted(eps), ctx);
            let pairs = mine
                .iter()
                .filter(|(k, _)| k.as_str() != "ceiling_cr")
                .filter_map(|(k, m)| {
                    let b = base.get(k)?;
                    Some((k.clone(), stats::paired(m, b, baseline)?))
                })
                .collect();
            (p.to_string(), pairs)
        })
        .collect()
}

/// The mean cost per episode, and per uncached ceiling.
pub fn cost(episodes: &[EpisodeRecord], ceilings: &[CeilingRecord]) -> Cost {
    let per =
        |f: &dyn Fn(&EpisodeRecord) -> f64| stats::mean(episodes.iter().map(f)).unwrap_or(0.0);
    let views = |f: fn(&ViewRecord) -> f64| {
        move |e: &EpisodeRecord| e.views.iter().map(f).sum::<f64>() / 1e3
    };
    Cost {
        render_s: per(&views(|v| v.cost.render_ms)),
        fusion_s: per(&views(|v| v.cost.fusion_ms)),
        metrics_s: per(&views(|v| v.cost.metrics_ms)),
        chamfer_s: per(&|e| e.chamfer_ms / 1e3),
        recon_s: per(&views(|v| v.cost.recon_ms)),
        plan_s: per(&views(|v| v.plan_ms)),
        episode_s: per(&|e| e.wall_s),
        ceiling_s: stats::mean(ceilings.iter().filter(|c| !c.cached).map(|c| c.wall_s))
            .unwrap_or(0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hestia_sim::ceiling::Ceiling;
    use hestia_sim::recon::{FScore, ReconScore};

    fn episode(mesh: &str, planner: &str, crs: &[f32], failure: Option<&str>) -> EpisodeRecord {
        EpisodeRecord {
            mesh: mesh.into(),
            category: "c".into(),
            position: [0.0, 0.0],
            planner: planner.into(),
            repetition: 0,
            seed: 0,
            views: crs
                .iter()
                .enumerate()
                .map(|(i, &c)| ViewRecord {
                    view: i + 1,
                    cr: Some(c),
                    cr_1m: c,
                    face_cr: c,
                    point_cr: c,
                    plan_ms: i as f64,
                    pose: [0.0; 5],
                    collided: false,
                    repeat: i == 3,
                    fallback: false,
                    guarded: false,
                    stalled: false,
                    cost: Default::default(),
                    route: Vec::new(),
                    route_m: 0.0,
                    crossings: 0,
                    closest_m: None,
                    crash: false,
                    straight_crosses: false,
                    max_height: None,
                    look_around: false,
                    recon: None,
                })
                .collect(),
            chamfer: failure.is_none().then_some(ChamferRecord {
                view: 30,
                accuracy_cm: 1.0,
                completeness_cm: 2.0,
                cd_cm: 3.0,
            }),
            failure: failure.map(Into::into),
            wall_s: 1.0,
            chamfer_ms: 0.0,
        }
    }

    fn ctx(views: usize) -> SummaryContext<'static> {
        SummaryContext {
            views,
            ceilings: &[],
            excluded: &[],
        }
    }

    #[test]
    fn failures_count_at_their_last_view_and_meshes_count_once() {
        let crs: Vec<f32> = (1..=30).map(|i| i as f32).collect();
        let eps = vec![
            episode("m", "a", &crs, None),
            episode("m", "a", &crs, None),
            // Stopped after 10 views: held at 10 for views 15 and 30.
            episode("n", "a", &crs[..10], Some("planner failed")),
        ];
        let s = summarise_all(&eps, &ctx(30));
        let a = &s["a"];
        let g = |k: &str| a.values[k];
        assert_eq!(g("cr@5"), 5.0);
        assert_eq!(g("cr@15"), (15.0 + 10.0) / 2.0);
        assert_eq!(g("cr@30"), (30.0 + 10.0) / 2.0);
        assert_eq!(g("cd_cm@30"), 3.0, "the failed episode has no CD");
        assert_eq!((a.episodes, a.failures), (3, 1));
        // Mesh m: 15.5; mesh n: views 1..10 then 10 for 20 views.
        let n_auc = ((1..=10).sum::<i32>() as f64 + 200.0) / 30.0;
        assert!((g("auc@30") - (15.5 + n_auc) / 2.0).abs() < 1e-4);
        // View 4 of each episode repeats: 3 of 29 + 29 + 9 planned views.
        assert!((g("repeat_views") - 300.0 / 67.0).abs() < 1e-9);
        assert!(!a.values.contains_key("ceiling_cr"));
    }

    fn scored(f5: f32) -> Option<ReconScore> {
        Some(ReconScore {
            scores: F_DISTANCES_M
                .iter()
                .map(|&d| FScore::from_shares(d, f5 / 100.0, f5 / 100.0))
                .collect(),
            triangles: 1,
            blocks: 1,
        })
    }

    #[test]
    fn reconstruction_scores_are_held_at_the_last_view_and_paired() {
        let crs: Vec<f32> = (1..=30).map(|i| i as f32).collect();
        let mut eps = Vec::new();
        for (i, m) in ["m", "n", "o"].iter().enumerate() {
            // a: 50 / 60 / 70 at the checkpoints; b: 40 at each, and on mesh o it stopped
            // after 12 views, scored there at 45 (held for 15 and 30).
            let mut a = episode(m, "a", &crs, None);
            for (v, f) in [(5, 50.0), (15, 60.0), (30, 70.0)] {
                a.views[v - 1].recon = scored(f + i as f32);
            }
            let mut b = episode(m, "b", &crs[..if i == 2 { 12 } else { 30 }], None);
            for v in [5, 15, 30] {
                if let Some(view) = b.views.get_mut(v - 1) {
                    view.recon = scored(40.0);
                }
            }
            if i == 2 {
                b.views[11].recon = scored(45.0);
            }
            eps.push(a);
            eps.push(b);
        }
        let s = summarise_all(&eps, &ctx(30));
        let (a, b) = (&s["a"].values, &s["b"].values);
        assert!((a["f_5cm@5"] - 51.0).abs() < 1e-4 && (a["f_2cm@30"] - 71.0).abs() < 1e-4);
        assert!((a["precision_5cm@15"] - 61.0).abs() < 1e-4);
        assert!((b["f_5cm@30"] - (40.0 + 40.0 + 45.0) / 3.0).abs() < 1e-4);
        let p = pair_all(&eps, &ctx(30), "b");
        assert!((p["a"]["f_5cm@5"].mean_diff - (10.0 + 11.0 + 12.0) / 3.0).abs() < 1e-4);
        assert_eq!(p["a"]["recall_2cm@30"].meshes, 3);
        // Without a reconstruction, no key.
        let plain = summarise_all(&[episode("m", "a", &crs, None)], &ctx(30));
        assert!(!plain["a"].values.keys().any(|k| k.starts_with("f_")));
    }

    #[test]
    fn keys_beyond_the_budget_are_absent() {
        let eps = vec![episode("m", "a", &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], None)];
        let a = &summarise_all(&eps, &ctx(6))["a"];
        assert!(a.values.contains_key("cr@5") && a.values.contains_key("point_cr@5"));
        assert!(!a.values.contains_key("cr@15") && !a.values.contains_key("cr@30"));
        assert!(!a.values.contains_key("cd_cm@30") && !a.values.contains_key("auc@30"));
    }

    #[test]
    fn excluded_meshes_and_ceilings() {
        let crs: Vec<f32> = (1..=30).map(|i| i as f32).collect();
        let eps = vec![
            episode("m", "a", &crs, None),
            episode("flat", "a", &[0.0; 30], None),
            episode("m", "b", &[10.0; 30], None),
        ];
        let ceilings = [CeilingRecord {
            mesh: "m".into(),
            position: [0.0, 0.0],
            ceiling: Ceiling {
                cr: Some(60.0),
                views: 100,
            },
            wall_s: 1.0,
            cached: false,
        }];
        let excluded = ["flat".to_string()];
        let c = SummaryContext {
            views: 30,
            ceilings: &ceilings,
            excluded: &excluded,
        };
        let s = summarise_all(&eps, &c);
        assert_eq!(
            s["a"].values["cr@30"], 30.0,
            "the flat mesh is not averaged in"
        );
        assert_eq!(s["a"].values["ceiling_cr"], 60.0);
        assert_eq!(s["a"].values["cr_of_ceiling@30"], 50.0);
        let p = pair_all(&eps, &c, "b");
        assert_eq!(p["a"]["cr@30"].mean_diff, 20.0);
        assert_eq!(p["a"]["cr@30"].meshes, 1);
        assert!(!p.contains_key("b") && !p["a"].contains_key("ceiling_cr"));
    }

    /// `n` views of `planner` on `mesh`, `leg_m` metres flown to each planned view, CR
    /// `cr(k)` at view k (1-based), every transit 2 m from the object.
    fn flight(
        mesh: &str,
        planner: &str,
        n: usize,
        leg_m: f32,
        cr: impl Fn(usize) -> f32,
    ) -> EpisodeRecord {
        let crs: Vec<f32> = (1..=n).map(cr).collect();
        let mut e = episode(mesh, planner, &crs, None);
        for v in &mut e.views[1..] {
            v.route = vec![[0.0, 0.0, 5.0], [leg_m, 0.0, 5.0]];
            v.route_m = leg_m;
            v.closest_m = Some(2.0);
        }
        e
    }

    #[test]
    fn cr_at_a_flown_budget_is_the_last_view_within_it() {
        // 10 m a transit: 50 m flown on arrival at view 6 (within 50 m: counted).
        let e = flight("m", "a", 30, 10.0, |k| k as f32);
        assert_eq!(e.flown_m(), Some(290.0));
        assert_eq!(e.cr_at_flown(50.0), Some(6.0));
        assert_eq!(e.cr_at_flown(59.9), Some(6.0));
        assert_eq!(e.cr_at_flown(100.0), Some(11.0));
        // Never flies 500 m: its final CR. Nothing flown yet: the first view's.
        assert_eq!(e.cr_at_flown(500.0), Some(30.0));
        assert_eq!(e.cr_at_flown(5.0), Some(1.0));
        // A stopped episode counts its last view.
        let short = flight("m", "a", 4, 10.0, |k| k as f32);
        assert_eq!(short.cr_at_flown(200.0), Some(4.0));
        assert_eq!(
            EpisodeRecord::failed("m", "c", [0.0; 2], "a", "x".into()).cr_at_flown(50.0),
            None
        );
    }

    #[test]
    fn cr_at_flown_metres_is_paired_between_planners_and_transits_are_counted() {
        // a: 10 m per transit, CR 2k. b: 30 m per transit, CR 3k (+2 on odd meshes).
        // At 50 m: a at view 6 (12), b at view 2 (6 or 8): differences 6 and 4.
        // At 100 m: a at view 11 (22), b at view 4 (12 or 14): 10 and 8.
        let mut eps = Vec::new();
        for i in 0..6 {
            let m = format!("m{i}");
            let odd = (i % 2) as f32 * 2.0;
            eps.push(flight(&m, "a", 30, 10.0, |k| 2.0 * k as f32));
            eps.push(flight(&m, "b", 30, 30.0, move |k| 3.0 * k as f32 + odd));
        }
        // One transit of b on m0 goes through the object.
        let v = &mut eps[1].views[3];
        (v.crossings, v.closest_m, v.crash) = (1, Some(0.0), true);
        // One of a's comes within the body radius without crossing.
        let v = &mut eps[0].views[5];
        (v.closest_m, v.crash) = (Some(0.2), true);
        let s = summarise_all(&eps, &ctx(30));
        let (a, b) = (&s["a"].values, &s["b"].values);
        assert_eq!(
            (a["cr@50m"], a["cr@100m"], a["cr@200m"]),
            (12.0, 22.0, 42.0)
        );
        assert_eq!((b["cr@50m"], b["cr@100m"]), (7.0, 13.0));
        assert_eq!((a["flown_m"], b["flown_m"]), (290.0, 870.0));
        assert_eq!(a["flown_m_ci95"], 0.0, "the same on every mesh");
        assert_eq!(b["crossing_transits"], 1.0);
        assert!((b["crossing_transits_pct"] - 100.0 / (29.0 * 6.0)).abs() < 1e-9);
        assert_eq!((b["crossing_episodes"], b["crash_episodes"]), (1.0, 1.0));
        assert_eq!((a["crossing_episodes"], a["crash_episodes"]), (0.0, 1.0));
        assert_eq!(
            (a["crossing_transits"], a["crossing_transits_pct"]),
            (0.0, 0.0)
        );
        // Distances are f32 in the episode: 0.2 widens to 0.2000000029...
        assert!(
            (a["closest_m_min"] - 0.2).abs() < 1e-6,
            "{}",
            a["closest_m_min"]
        );
        assert_eq!(a["closest_m_median"], 2.0);
        assert_eq!(b["closest_m_min"], 0.0);
        // Paired over meshes with the coverage comparisons' bootstrap.
        let p = pair_all(&eps, &ctx(30), "b");
        let at50 = &p["a"]["cr@50m"];
        assert_eq!((at50.mean_diff, at50.meshes), (5.0, 6));
        assert!(
            at50.ci95[0] >= 4.0 && at50.ci95[1] <= 6.0 && at50.separates(),
            "{at50:?}"
        );
        assert_eq!(p["a"]["cr@100m"].mean_diff, 9.0);
        assert_eq!(p["a"]["flown_m"].mean_diff, -580.0);
        // The first view has no transit: a one-view episode flies nothing.
        let one = summarise_all(&[flight("m", "a", 1, 10.0, |_| 1.0)], &ctx(30));
        assert_eq!(one["a"].values["flown_m"], 0.0);
        assert!(!one["a"].values.contains_key("closest_m_min"));
        assert!(!one["a"].values.contains_key("crossing_transits_pct"));
    }
}
