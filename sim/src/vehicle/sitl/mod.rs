//! Software in the loop: `hestia-vehicle` and `hestia-firmware` as real processes.
//!
//! The pairing ([`vehicle_flags`], [`firmware_toml`]): one scene, safe box, origin and
//! home shared by the vehicle's flags and the onboard program's config. The launcher
//! ([`Sitl`]) starts both from that one definition, for `hestia sitl` and the end-to-end
//! tests alike, so they cannot drift apart.

use std::path::Path;

mod launch;

pub use super::collision::DEFAULT_BODY_RADIUS_M;
pub use launch::{Finished, FirmwareReport, READY_TIMEOUT, Sitl, SitlOptions};

/// The vehicle's flags that agree with [`firmware_toml`].
pub fn vehicle_flags() -> Vec<String> {
    [
        "--scene-min=-10,-10,0",
        "--scene-max=10,10,20",
        "--origin-ned=0,0,0",
        "--home=0,-9",
        "--safe-min=-9.5,-9.5,1",
        "--safe-max=9.5,9.5,12",
    ]
    .map(String::from)
    .to_vec()
}

/// A TOML basic string.
fn toml_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_control() => out.push_str(&format!("\\u{:04X}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// The onboard program's config for a SITL run against a vehicle listening on
/// `mavlink` (MAVLink) and `camera` (frames); keys as in `firmware/config/sitl.toml`.
/// `extra` lines are appended after the `[planner]` keys.
pub fn firmware_toml(
    mavlink: &str,
    camera: &str,
    planner: &str,
    model: Option<&Path>,
    views: usize,
    extra: &[String],
) -> String {
    let model = model.map_or(String::new(), |m| {
        format!("model = {}", toml_string(&m.display().to_string()))
    });
    format!(
        r#"# Written for a SITL run.
[mavlink]
endpoint = "udpout:{mavlink}"

[scene]
min = [-10.0, -10.0, 0.0]
max = [10.0, 10.0, 20.0]
origin_ned = [0.0, 0.0, 0.0]

[safety]
safe_min = [-9.5, -9.5, 1.0]
safe_max = [9.5, 9.5, 12.0]

[mission]
views = {views}
finish = "rtl"

[camera]
source = "sitl"
address = "{camera}"

[service]
state_directory = "state"             # the run's own model store

[planner]
name = "{planner}"
{model}
{}
"#,
        extra.join("\n")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_paths_are_escaped() {
        let t = firmware_toml(
            "127.0.0.1:1",
            "127.0.0.1:2",
            "policy",
            Some(Path::new("C:\\a \"b\"\u{1}.onnx")),
            3,
            &[],
        );
        assert!(t.contains(r#"model = "C:\\a \"b\"\u0001.onnx""#), "{t}");
    }
}
