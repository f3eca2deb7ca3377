//! `hestia-vehicle`: the mock flight controller and SITL camera (see `hestia_sim::vehicle`).

use clap::Parser;

fn main() -> anyhow::Result<()> {
    let args = hestia_sim::vehicle::VehicleArgs::parse();
    hestia_sim::vehicle::run(args)?;
    Ok(())
}
