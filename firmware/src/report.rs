//! The firmware's machine-readable summary, `HESTIA_RESULT {json}` on stdout: the
//! `hestia-report` crate (`firmware/report/`), re-exported here so the firmware and its
//! users name it `hestia_firmware::report`. Its own crate so that a reader of the line
//! (the simulator's SITL launcher) does not link the onboard program.

pub use hestia_report::*;
