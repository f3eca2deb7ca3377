//! Prints the ground-truth surface of every mesh of a manifest at the five evaluation
//! positions: one line per (mesh, position) with the surface voxels' flat indices on
//! the planner's grid. Diff two runs (before and after a change to the voxeliser) to
//! count how many surface voxels moved.
//!
//! `cargo run --release -p hestia-sim --example surface_stats -- MANIFEST > out.tsv`

use hestia_core::{DEFAULT_G, SceneBox};
use hestia_sim::dataset::open_sources;
use hestia_sim::placement::Placement;
use hestia_sim::truth::{GroundTruth, TruthOptions};

fn main() -> anyhow::Result<()> {
    let spec = std::env::args()
        .nth(1)
        .ok_or_else(|| anyhow::anyhow!("usage: surface_stats MANIFEST"))?;
    let opts = TruthOptions {
        points: 0,
        ..TruthOptions::default()
    };
    for source in open_sources(&spec, 8)? {
        for p in Placement::evaluation() {
            let mesh = source.load_placed(&p)?;
            let truth = GroundTruth::<DEFAULT_G>::build(&mesh, &SceneBox::default(), &opts)?;
            let surface: Vec<String> = hestia_core::scene::voxels::<DEFAULT_G>()
                .filter(|v| v[2] >= 1 && truth.is_surface(*v))
                .map(|v| format!("{}", (v[0] * DEFAULT_G + v[1]) * DEFAULT_G + v[2]))
                .collect();
            println!(
                "{}\t{},{}\t{}\t{}",
                source.name(),
                p.tx,
                p.ty,
                surface.len(),
                surface.join(",")
            );
        }
    }
    Ok(())
}
