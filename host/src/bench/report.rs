//! The benchmark's records: each episode's, the ceilings', the summary's and the cost's
//! (computed by [`super::summary`], written by [`super::files`]).
//!
//! Values at a metres-flown budget `B` (`cr@50m`, ...): the headline CR of the last view
//! reached within `B` metres of flight, the route lengths of the transits before it
//! summed ([`EpisodeRecord::cr_at_flown`]); an episode that never flies `B` metres
//! counts its final CR.

use hestia_sim::ceiling::Ceiling;
use hestia_sim::episode::ViewRecord;
use hestia_sim::recon::{FScore, ReconScore};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use super::stats::Paired;

/// The views at which every coverage metric is reported (and the reconstruction scored).
pub const CHECKPOINTS: [usize; 3] = hestia_sim::episode::CHECKPOINTS;

/// The view of Chamfer distance and AUC.
pub const FINAL_VIEW: usize = 30;

/// The metres-flown budgets at which headline CR is reported (`cr@50m`, ...).
pub const FLOWN_BUDGETS_M: [u32; 3] = [50, 100, 200];

/// Chamfer distance of an episode, cm, at the view it was measured.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct ChamferRecord {
    /// The view it was measured after.
    pub view: usize,
    /// Captured -> truth.
    pub accuracy_cm: f32,
    /// Truth -> captured.
    pub completeness_cm: f32,
    /// Their sum.
    pub cd_cm: f32,
}

/// One (mesh, position, planner, seed) episode.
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
    /// Which of the `--seeds` repetitions (0-based).
    pub repetition: usize,
    /// The episode's seed (from planner, mesh, position and repetition).
    pub seed: u64,
    /// Views in order.
    pub views: Vec<ViewRecord>,
    /// Chamfer distance.
    pub chamfer: Option<ChamferRecord>,
    /// Why the episode failed, if it did.
    pub failure: Option<String>,
    /// Wall time of the episode, s.
    pub wall_s: f64,
    /// Wall time of its Chamfer pass, ms.
    pub chamfer_ms: f64,
}

/// A coverage metric of a view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// Headline CR on the evaluation grid.
    Cr,
    /// CR on the planner's 1 m grid.
    Cr1m,
    /// Face CR.
    FaceCr,
    /// Point CR at 0.1 m.
    PointCr,
}

impl Metric {
    /// Every coverage metric.
    pub const ALL: [Metric; 4] = [Metric::Cr, Metric::Cr1m, Metric::FaceCr, Metric::PointCr];

    /// The summary key's stem (`cr`, `cr_1m`, ...).
    pub fn key(self) -> &'static str {
        match self {
            Metric::Cr => "cr",
            Metric::Cr1m => "cr_1m",
            Metric::FaceCr => "face_cr",
            Metric::PointCr => "point_cr",
        }
    }

    pub(super) fn of(self, v: &ViewRecord) -> Option<f32> {
        match self {
            Metric::Cr => v.cr,
            Metric::Cr1m => Some(v.cr_1m),
            Metric::FaceCr => Some(v.face_cr),
            Metric::PointCr => Some(v.point_cr),
        }
    }
}

/// A figure of the reconstruction's score ([`hestia_sim::recon`]), percent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReconMetric {
    /// F-score.
    F,
    /// Precision (accuracy): reconstruction within d of the truth.
    Precision,
    /// Recall (completeness): truth within d of the reconstruction.
    Recall,
}

impl ReconMetric {
    /// Every figure.
    pub const ALL: [ReconMetric; 3] = [ReconMetric::F, ReconMetric::Precision, ReconMetric::Recall];

    /// The summary key's stem at distance `d_m` (`f_5cm`, `precision_2cm`, ...).
    pub fn key(self, d_m: f32) -> String {
        let stem = match self {
            ReconMetric::F => "f",
            ReconMetric::Precision => "precision",
            ReconMetric::Recall => "recall",
        };
        format!("{stem}_{}cm", (d_m * 100.0).round() as u32)
    }

    pub(super) fn of(self, s: &FScore) -> f32 {
        match self {
            ReconMetric::F => s.f,
            ReconMetric::Precision => s.precision,
            ReconMetric::Recall => s.recall,
        }
    }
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
            repetition: 0,
            seed: 0,
            views: Vec::new(),
            chamfer: None,
            failure: Some(why),
            wall_s: 0.0,
            chamfer_ms: 0.0,
        }
    }

    /// `metric` after `n` views of a `budget`-view run: the last view's value if the
    /// episode stopped sooner; `None` beyond the budget or without any view.
    pub fn at(&self, metric: Metric, n: usize, budget: usize) -> Option<f32> {
        if n > budget || n == 0 {
            return None;
        }
        let v = self.views.get(n.min(self.views.len()).checked_sub(1)?)?;
        metric.of(v)
    }

    /// The reconstruction's score after `n` views of a `budget`-view run: the score of
    /// view `n`, or of the last view if the episode stopped sooner (the episode scores
    /// its checkpoints and its last view); `None` beyond the budget, without any view or
    /// without a reconstruction.
    pub fn recon_at(&self, n: usize, budget: usize) -> Option<&ReconScore> {
        if n > budget || n == 0 {
            return None;
        }
        self.views
            .get(n.min(self.views.len()).checked_sub(1)?)?
            .recon
            .as_ref()
    }

    /// AUC over views 1..n: mean headline CR, percent, missing views at the last value.
    pub fn auc(&self, n: usize, budget: usize) -> Option<f32> {
        let vals: Option<Vec<f32>> = (1..=n).map(|k| self.at(Metric::Cr, k, budget)).collect();
        let vals = vals?;
        Some(vals.iter().sum::<f32>() / n as f32)
    }

    /// Views the planner chose (all but the first), each reached by a transit.
    pub(super) fn planned(&self) -> &[ViewRecord] {
        self.views.get(1..).unwrap_or(&[])
    }

    /// Metres flown over the episode: its transits' route lengths summed (`None` without
    /// any view).
    pub fn flown_m(&self) -> Option<f32> {
        (!self.views.is_empty())
            .then(|| self.views.iter().map(|v| f64::from(v.route_m)).sum::<f64>() as f32)
    }

    /// Headline CR once `budget_m` metres are flown: the CR of the last view whose
    /// cumulative route length (the routes flown to it and to every view before it) is
    /// at most `budget_m`. The first view has flown nothing, so there always is one; an
    /// episode that never flies `budget_m` metres gives its last view's CR. `None`
    /// without any view or without a headline CR.
    pub fn cr_at_flown(&self, budget_m: f32) -> Option<f32> {
        let mut flown = 0.0f64;
        let mut last = None;
        for v in &self.views {
            flown += f64::from(v.route_m);
            if flown > f64::from(budget_m) {
                break;
            }
            last = Some(v);
        }
        last?.cr
    }
}

/// The ceiling of one placement.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CeilingRecord {
    /// Mesh name.
    pub mesh: String,
    /// Object position.
    pub position: [f32; 2],
    /// What the dense capture reached.
    pub ceiling: Ceiling,
    /// Time to compute it, s (0 when read from the cache).
    pub wall_s: f64,
    /// Read from the cache.
    pub cached: bool,
}

/// Where the run's time went, mean per episode, s.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Default)]
pub struct Cost {
    /// Rendering the metric frames (the planner's frames derived from them).
    pub render_s: f64,
    /// Fusing the planner's frames.
    pub fusion_s: f64,
    /// Updating the per-view metrics.
    pub metrics_s: f64,
    /// The Chamfer pass.
    pub chamfer_s: f64,
    /// The reconstruction: fusing the planner's frames into its TSDF, meshing and
    /// scoring it at the checkpoints.
    #[serde(default)]
    pub recon_s: f64,
    /// Planning.
    pub plan_s: f64,
    /// The whole episode.
    pub episode_s: f64,
    /// Computing one placement's ceiling (uncached ones only).
    pub ceiling_s: f64,
}

/// The per-planner summary, with the issue's keys. A key whose view lies beyond
/// `--views` is absent.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct PlannerSummary {
    /// `cr@5`, `cr_1m@15`, `face_cr@30`, `point_cr@5`, ... (percent), `cd_cm@30`,
    /// `cd_acc_cm@30`, `cd_comp_cm@30` (cm), `auc@30`, `ceiling_cr`, `cr_of_ceiling@30`,
    /// `repeat_views`, `fallback_views`, `guarded_views` (percent of planned views), `plan_ms_median`,
    /// `plan_ms_p99`; `cr@50m`, `cr@100m`, `cr@200m` (headline CR at a metres-flown
    /// budget, percent), `flown_m` (metres flown per episode) and `flown_m_ci95` (the
    /// half width of its 95% normal interval over meshes); `crossing_transits` (transits
    /// with a leg through the object, a count) and `crossing_transits_pct` (percent of
    /// transits), `crossing_episodes`, `crash_episodes` (counts), `straight_crossings`
    /// (transits whose straight line from view to view would cross the object, a
    /// count: what the routes avoided), `closest_m_min`,
    /// `closest_m_median` (closest approach of a transit to the surface, m); with the
    /// reconstruction, `f_5cm@N`, `precision_5cm@N`, `recall_5cm@N` and the same at
    /// `2cm` (percent, [`hestia_sim::recon`]) at each checkpoint.
    #[serde(flatten)]
    pub values: BTreeMap<String, f64>,
    /// Episodes run.
    pub episodes: usize,
    /// Episodes that stopped early (their values count, held at their last view).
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
    /// Repetitions per (mesh, position, planner).
    pub seeds: usize,
    /// Edge of the evaluation grid's cells, m.
    pub eval_resolution: f32,
    /// Voxel of the reconstruction's TSDF, m (`None`: no reconstruction, `--no-recon`).
    #[serde(default)]
    pub recon_voxel_m: Option<f32>,
    /// The planner's camera (`--camera`; files from before it: the paper's).
    #[serde(default = "paper")]
    pub camera: String,
    /// The planner every other is paired against.
    pub baseline: String,
    /// Wall time of the whole run, s.
    pub wall_s: f64,
    /// Mean cost per episode.
    pub cost: Cost,
    /// Meshes with no counted evaluation cell (left out of every mean).
    pub excluded: Vec<String>,
    /// The ceiling of every placement.
    pub ceilings: Vec<CeilingRecord>,
    /// Every episode, sorted by mesh, planner, position and repetition.
    pub episodes: Vec<EpisodeRecord>,
    /// Keyed by planner.
    pub summary: BTreeMap<String, PlannerSummary>,
    /// Keyed by category, then planner.
    pub categories: BTreeMap<String, BTreeMap<String, PlannerSummary>>,
    /// `paired[planner]["cr@5"]`: the per-mesh difference against the baseline.
    pub paired: BTreeMap<String, BTreeMap<String, Paired>>,
}

fn paper() -> String {
    "paper".into()
}
