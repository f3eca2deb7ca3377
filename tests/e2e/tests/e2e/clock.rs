//! A camera on the companion's clock: the SITL camera stamps its frames in the machine's
//! CLOCK_MONOTONIC (as a camera bridge beside the firmware does), the flight controller's
//! boot clock runs 37 s ahead and 50 ppm fast, and the firmware, by TIMESYNC, still poses
//! every frame within 5 ms of the instant the vehicle rendered it.

use std::collections::HashMap;
use std::time::Duration;

use hestia_e2e::{Flavour, Run, RunOpts, VehicleEvent, note, serial};

/// `frame SEQ: companion monotonic M us is flight controller FC us`, from the log.
fn posed_frames(log: &str) -> HashMap<u32, u64> {
    let mut out = HashMap::new();
    for line in log.lines() {
        let Some(rest) = line.split("frame ").nth(1) else {
            continue;
        };
        let Some((seq, rest)) = rest.split_once(": companion monotonic ") else {
            continue;
        };
        let Some(fc) = rest
            .split("is flight controller ")
            .nth(1)
            .and_then(|r| r.split(" us").next())
        else {
            continue;
        };
        if let (Ok(seq), Ok(fc)) = (seq.trim().parse(), fc.trim().parse()) {
            out.insert(seq, fc);
        }
    }
    out
}

#[test]
fn frames_in_the_companion_clock_are_posed_within_5_ms_against_a_skewed_drifting_clock() {
    let _one = serial();
    for autopilot in [Flavour::ArduPilot, Flavour::Px4] {
        posed_within_5_ms(autopilot);
    }
}

fn posed_within_5_ms(autopilot: Flavour) {
    let mut o = RunOpts::new(autopilot, 3);
    // Real time: the simulated clock is the flight controller's, and at a speed-up it
    // would run that many times faster than the companion's.
    o.speedup = 1.0;
    o.vehicle_args = [
        "--clock-offset-s=37",
        "--clock-drift-ppm=50",
        "--camera-clock=monotonic",
    ]
    .map(String::from)
    .to_vec();
    let flown = Run::fly(&o, Duration::from_secs(300));
    let rendered: HashMap<u32, u64> = flown
        .run
        .seen
        .iter()
        .filter_map(|e| match e {
            VehicleEvent::Capture { seq, fc_us, .. } => Some((*seq, *fc_us)),
            _ => None,
        })
        .collect();
    let posed = posed_frames(&flown.log);
    let mut worst = 0i64;
    let mut compared = 0;
    for (seq, fc_us) in &rendered {
        let Some(&at) = posed.get(seq) else { continue };
        let off = at as i64 - *fc_us as i64;
        worst = worst.max(off.abs());
        compared += 1;
        assert!(
            off.abs() < 5_000,
            "frame {seq} posed at {at} us of the flight controller's clock, rendered at {fc_us} us ({off} us off)"
        );
    }
    note(&format!(
        "{autopilot:?}: {compared} frames stamped in CLOCK_MONOTONIC posed within {worst} us of their flight-controller time"
    ));
    assert!(
        compared >= 3 && rendered.keys().all(|s| posed.contains_key(s)),
        "rendered {rendered:?}, posed {posed:?}\n{}",
        flown.log
    );
    assert!(
        rendered.values().all(|&t| t > 37_000_000),
        "the clock was 37 s ahead: {rendered:?}"
    );
    flown.run.keep_if_asked();
}
