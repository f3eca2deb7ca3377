//! How much a candidate label loses to its render size: for states along frontier-flown
//! episodes, every candidate's true gain (new 0.25 m evaluation cells) from renders of
//! several sizes, and the 900 px gain of each size's best candidate as a share of the
//! best 900 px gain. Run:
//! `cargo run --release -p hestia-train --example label_resolution -- MANIFEST [MESHES]`.

use std::sync::Arc;

use hestia_core::planner::{CandidateSampler, CandidateSet, Frontier, PlanContext, Planner};
use hestia_core::{DEFAULT_G, SceneBox};
use hestia_sim::dataset::Dataset;
use hestia_sim::env::{EnvConfig, EvalEnv, PlacedScene};
use hestia_sim::mesh::UpAxis;
use hestia_sim::placement::{Placement, place};
use hestia_sim::render::{DepthRenderer as _, Image};
use hestia_sim::truth::TruthOptions;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let ds = Dataset::open(std::path::Path::new(&args[1]))?;
    let n: usize = args.get(2).map_or(Ok(4), |s| s.parse())?;
    let sizes = [100u32, 150, 200, 300, 900];
    let mut share = vec![Vec::new(); sizes.len()];
    for src in ds
        .sources()
        .iter()
        .step_by((ds.sources().len() / n).max(1))
        .take(n)
    {
        let mesh = place(&src.load()?, UpAxis::Z, &Placement::at(4.0, -4.0));
        let placed = Arc::new(PlacedScene::<DEFAULT_G>::new(
            &mesh,
            &SceneBox::default(),
            &TruthOptions::default(),
        )?);
        let cfg = EnvConfig::default();
        let mut env = EvalEnv::<DEFAULT_G>::new(cfg, 30)?;
        env.reset_eval(placed.clone());
        env.capture(&env.start_pose()?)?;
        let mut fr = Frontier::<DEFAULT_G>::new(Default::default(), 1);
        let mut sampler = CandidateSampler::<DEFAULT_G>::new(2);
        let mut set = CandidateSet::default();
        let mut frame = Image::default();
        for _ in 0..5 {
            let (pose, limits) = (env.pose().unwrap(), env.limits()?);
            let reach = Box::new(hestia_core::route::Reach::from_grid(
                env.grid(),
                &limits,
                env.inflation(),
                &pose.position,
            ));
            let ctx = PlanContext {
                grid: env.grid(),
                pose,
                limits,
                intrinsics: cfg.camera,
                views_taken: env.views(),
                budget: 30,
                image: None,
                reach: &reach,
            };
            sampler
                .sample(&ctx, &mut set)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let gains: Vec<Vec<f32>> = sizes
                .iter()
                .map(|&s| {
                    let k = cfg.camera.scaled(s, s);
                    set.views
                        .iter()
                        .map(|vp| {
                            let pose = vp.pose().unwrap();
                            placed
                                .renderer()
                                .render_into(&k, &pose, &mut frame)
                                .unwrap();
                            env.new_cells(&frame, &k, &pose) as f32
                        })
                        .collect()
                })
                .collect();
            let fine = gains.last().unwrap();
            let best = fine.iter().copied().fold(0.0, f32::max);
            for (i, g) in gains.iter().enumerate() {
                let arg = (0..g.len()).max_by(|&a, &b| g[a].total_cmp(&g[b])).unwrap();
                share[i].push(fine[arg] / best.max(1.0));
            }
            let vp = fr.plan(&ctx).map_err(|e| anyhow::anyhow!("{e}"))?;
            env.capture(&vp.pose()?)?;
        }
        eprintln!("{} done", src.name());
    }
    for (s, v) in sizes.iter().zip(&share) {
        println!(
            "label {s} px: its best candidate gains {:.3} of the best 900 px gain (mean over {} states)",
            v.iter().sum::<f32>() / v.len() as f32,
            v.len()
        );
    }
    Ok(())
}
