//! The Pi's build of the companion: `hestia-firmware` cross-built for aarch64 and run
//! under qemu as a Pi 4 (Cortex-A72) flies the shipped policy against the host's
//! `hestia-vehicle` over real UDP on loopback, both autopilots at the default speed-up.
//! Emulated, the companion is several times slower than on the host (one inference takes
//! about a second, past the plan deadline, so `frontier` flies most views): this is the
//! slow-companion test (the deadline path; PX4 must keep OFFBOARD). `policy::golden`
//! proves the policy's outputs on aarch64. Ignored in the plain test run:
//! `scripts/pi.sh sitl` runs it with `HESTIA_FIRMWARE` naming its qemu wrapper.

use std::path::Path;
use std::time::Duration;

use hestia_e2e::{Flavour, Flown, Impairment, Run, RunOpts, SPEEDUP, note, serial};

use crate::faults::assert_streams_within;

/// PX4 leaves OFFBOARD after 1 simulated second without a setpoint, a quarter second of
/// real time at the tests' speed-up; the emulated companion gets 0.2 s.
const SETPOINT_GAP_S: f64 = 0.2;
const VIEWS: usize = 12;

#[test]
#[ignore = "needs the aarch64 build under qemu: scripts/pi.sh sitl"]
fn the_aarch64_companion_under_qemu_flies_the_shipped_policy_on_both_autopilots() {
    let wrapper = std::env::var("HESTIA_FIRMWARE")
        .expect("HESTIA_FIRMWARE names the aarch64 build's qemu wrapper (scripts/pi.sh)");
    const {
        assert!(
            (1.0 / SPEEDUP) > SETPOINT_GAP_S,
            "PX4 leaves OFFBOARD after 1 s"
        )
    };
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/hestia-default.onnx");
    for autopilot in [Flavour::ArduPilot, Flavour::Px4] {
        let _one = serial();
        let mut o = RunOpts::new(autopilot, VIEWS);
        o.planner = "policy".into();
        o.model = Some(model.clone());
        // A clean proxy: it only times the companion's streams.
        o.link = Some((Impairment::default(), Impairment::default()));
        let Flown {
            run,
            report,
            fw,
            log,
        } = Run::fly(&o, Duration::from_secs(900));
        note(&format!(
            "{autopilot} aarch64 under qemu ({wrapper}): {} views, {} fallbacks, {} setpoints outside the box, OFFBOARD losses {}, longest stall {:.0} ms, face coverage {:.3}",
            fw.views_taken,
            fw.fallbacks,
            report.audit.violations,
            report.audit.offboard_losses,
            fw.longest_stall_ms,
            f64::from(report.coverage.faces_seen) / f64::from(report.coverage.faces_total.max(1))
        ));
        assert!(
            log.contains("on aarch64"),
            "the companion was not the aarch64 build:\n{log}"
        );
        assert!(fw.ok, "{fw:#?}\n{log}");
        assert_eq!(fw.planner, "policy");
        assert_eq!(fw.views_taken, VIEWS, "{fw:#?}");
        assert_eq!(report.audit.violations, 0, "{:?}", report.audit);
        assert_eq!(report.audit.offboard_losses, 0, "{:?}", report.audit);
        assert_streams_within(&format!("{autopilot} under qemu"), &run, SETPOINT_GAP_S);
        run.keep_if_asked();
    }
}
