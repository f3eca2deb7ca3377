//! Software in the loop: `hestia-vehicle` and `hestia-firmware` as real processes.
//!
//! The pairing ([`vehicle_flags`], [`firmware_toml`]): one scene, safe box, origin and
//! home shared by the vehicle's flags and the onboard program's config. The launcher
//! ([`Sitl`]) starts both from that one definition, for `hestia sitl` and the end-to-end
//! tests alike, so they cannot drift apart.
//!
//! Its own crate, beside the command line and the end-to-end tests that use it: the mock
//! flight controller (`hestia-sim`) is a peer of the companion, not its launcher.

use std::path::Path;

mod launch;

pub use hestia_sim::vehicle::collision::DEFAULT_BODY_RADIUS_M;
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
/// `extra` lines are TOML read as if they followed the `[planner]` keys (a line before
/// any header is a `[planner]` key) and merged into the config: a key they give wins, in
/// any section (`[mavlink]` included), and sections they add are added.
pub fn firmware_toml(
    mavlink: &str,
    camera: &str,
    planner: &str,
    model: Option<&Path>,
    views: usize,
    extra: &[String],
) -> anyhow::Result<String> {
    let model = model.map_or(String::new(), |m| {
        format!("model = {}", toml_string(&m.display().to_string()))
    });
    let base = format!(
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
finish = "home"

[camera]
source = "sitl"
address = "{camera}"

[service]
state_directory = "state"             # the run's own model store

[planner]
name = "{planner}"
{model}
"#
    );
    with_lines(&base, extra)
}

/// `config` with `lines` merged in, read as if they followed a `[planner]` header (see
/// [`firmware_toml`]).
pub fn with_lines(config: &str, lines: &[String]) -> anyhow::Result<String> {
    if lines.is_empty() {
        return Ok(config.to_string());
    }
    let mut table: toml::Table = toml::from_str(config)?;
    let extra: toml::Table = toml::from_str(&format!("[planner]\n{}", lines.join("\n")))
        .map_err(|e| anyhow::anyhow!("the extra firmware config lines: {e}"))?;
    merge(&mut table, extra);
    Ok(format!(
        "# Written for a SITL run.\n{}",
        toml::to_string(&table)?
    ))
}

/// `extra`'s keys into `base`, tables merged key by key.
fn merge(base: &mut toml::Table, extra: toml::Table) {
    for (k, v) in extra {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(e)) => merge(b, e),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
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
        )
        .unwrap();
        assert!(t.contains(r#"model = "C:\\a \"b\"\u0001.onnx""#), "{t}");
    }

    #[test]
    fn extra_lines_reach_any_section_and_win() {
        let extra = [
            "transit = \"straight\"",
            "[mavlink]",
            "signing_key_file = \"k.key\"",
            "[mission]",
            "views = 5",
            "[[mission.initial_views]]",
            "position = [0.0, -8.0, 2.0]",
            "look_at = [0.0, 0.0, 2.0]",
        ]
        .map(String::from);
        let t = firmware_toml("127.0.0.1:1", "127.0.0.1:2", "orbit", None, 3, &extra).unwrap();
        let v: toml::Table = toml::from_str(&t).unwrap();
        assert_eq!(v["planner"]["transit"].as_str(), Some("straight"));
        assert_eq!(v["planner"]["name"].as_str(), Some("orbit"));
        assert_eq!(v["mavlink"]["signing_key_file"].as_str(), Some("k.key"));
        assert_eq!(
            v["mavlink"]["endpoint"].as_str(),
            Some("udpout:127.0.0.1:1")
        );
        assert_eq!(v["mission"]["views"].as_integer(), Some(5));
        assert_eq!(v["mission"]["finish"].as_str(), Some("home"));
        assert_eq!(
            v["mission"]["initial_views"].as_array().map(Vec::len),
            Some(1)
        );
        assert!(
            firmware_toml("a", "b", "orbit", None, 3, &["[mavlink".into()]).is_err(),
            "a broken line is an error, not a config"
        );
    }
}
