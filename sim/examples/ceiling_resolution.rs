//! The per-placement ceiling captured with the planner's 300 x 300 camera against the
//! 900 x 900 metric camera, at the centre position, for every `step`-th mesh of a
//! manifest: how much the cheaper capture gives up.
//!
//! `cargo run --release -p hestia-sim --example ceiling_resolution -- MANIFEST [STEP]`

use std::time::Instant;

use hestia_core::{DEFAULT_G, SceneBox};
use hestia_sim::ceiling::ceiling;
use hestia_sim::dataset::open_sources;
use hestia_sim::env::{EnvConfig, PlacedScene};
use hestia_sim::placement::Placement;
use hestia_sim::truth::TruthOptions;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let spec = args
        .next()
        .ok_or_else(|| anyhow::anyhow!("usage: ceiling_resolution MANIFEST [STEP]"))?;
    let step: usize = args.next().map_or(Ok(8), |s| s.parse())?;
    let cfg = EnvConfig::default();
    println!("mesh\tceiling_300\tceiling_900\tviews\ts_300\ts_900");
    for source in open_sources(&spec, 8)?.into_iter().step_by(step.max(1)) {
        let mesh = source.load_placed(&Placement::at(0.0, 0.0))?;
        let placed =
            PlacedScene::<DEFAULT_G>::new(&mesh, &SceneBox::default(), &TruthOptions::default())?;
        let t = Instant::now();
        let coarse = ceiling(&placed, &cfg.camera)?;
        let t300 = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let fine = ceiling(&placed, &cfg.eval_camera)?;
        let t900 = t.elapsed().as_secs_f64();
        let f = |c: Option<f32>| c.map_or("-".into(), |c| format!("{c:.3}"));
        println!(
            "{}\t{}\t{}\t{}\t{t300:.1}\t{t900:.1}",
            source.name(),
            f(coarse.cr),
            f(fine.cr),
            coarse.views
        );
    }
    Ok(())
}
