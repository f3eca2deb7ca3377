//! `hestia bench` end to end: a real run over meshes the test writes, one of them
//! broken. The files parse, the summary has exactly the keys, the broken mesh
//! is counted as a failure without stopping the run, and the same seed gives the same
//! numbers.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

const KEYS: [&str; 11] = [
    "cr@5",
    "cr@15",
    "cr@30",
    "face_cr@30",
    "point_cr@30",
    "auc@30",
    "cd_cm@30",
    "plan_ms_median",
    "plan_ms_p99",
    "episodes",
    "failures",
];

/// An OBJ box with a lintel on two posts: an overhang, so some faces face down.
fn write_meshes(dir: &Path) {
    let mut obj = String::new();
    let boxes = [
        ([0.0, 0.0, 0.0], [1.0, 1.0, 3.0]),
        ([3.0, 0.0, 0.0], [4.0, 1.0, 3.0]),
        ([-0.5, -0.5, 3.0], [4.5, 1.5, 4.0]),
    ];
    for (k, (lo, hi)) in boxes.iter().enumerate() {
        for i in 0..8 {
            let x = if i & 1 == 0 { lo[0] } else { hi[0] };
            let y = if i & 2 == 0 { lo[1] } else { hi[1] };
            let z = if i & 4 == 0 { lo[2] } else { hi[2] };
            obj.push_str(&format!("v {x} {y} {z}\n"));
        }
        let b = k * 8 + 1;
        for f in [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ] {
            obj.push_str(&format!(
                "f {} {} {} {}\n",
                b + f[0],
                b + f[1],
                b + f[2],
                b + f[3]
            ));
        }
    }
    std::fs::write(dir.join("arch.obj"), obj).unwrap();
    std::fs::write(
        dir.join("broken.obj"),
        "v 0 0 0\nf 1 2 3 this is not an obj\n",
    )
    .unwrap();
}

fn hestia() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hestia"))
}

fn bench(meshes: &Path, out: &Path) -> Value {
    let status = hestia()
        .args([
            "bench",
            "--planners",
            "orbit,frontier",
            "--views",
            "4",
            "--positions",
            "0,0;4,-4",
            "--seed",
            "9",
        ])
        .arg("--meshes")
        .arg(meshes)
        .arg("--out")
        .arg(out)
        .status()
        .unwrap();
    assert!(status.success(), "hestia bench failed: {status}");
    for f in ["results.json", "results.csv", "summary.md", "cr_curves.png"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap()
}

#[test]
fn bench_writes_results_counts_failures_and_repeats() {
    let dir = tempfile::tempdir().unwrap();
    let meshes = dir.path().join("meshes");
    std::fs::create_dir(&meshes).unwrap();
    write_meshes(&meshes);
    let a = bench(&meshes, &dir.path().join("a"));
    let summary = a["summary"].as_object().unwrap();
    assert_eq!(summary.len(), 2);
    for (planner, s) in summary {
        let s = s.as_object().unwrap();
        let mut keys: Vec<&str> = s.keys().map(String::as_str).collect();
        keys.sort();
        let mut want = KEYS.to_vec();
        want.sort();
        assert_eq!(keys, want, "{planner}");
        assert_eq!(s["episodes"], 4, "{planner}: 2 meshes x 2 positions");
        assert_eq!(
            s["failures"], 2,
            "{planner}: the broken mesh at both positions"
        );
        let cr = s["cr@30"].as_f64().unwrap();
        assert!(cr > 0.0 && cr <= 100.0, "{planner}: cr {cr}");
    }
    let failed: Vec<&Value> = a["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| !e["failure"].is_null())
        .collect();
    assert_eq!(failed.len(), 4);
    assert!(
        failed
            .iter()
            .all(|e| e["failure"].as_str().unwrap().contains("broken")),
        "reason names the file"
    );
    // Same seed, same numbers (wall-clock fields aside).
    let b = bench(&meshes, &dir.path().join("b"));
    let strip = |v: &Value| {
        let mut s = v["summary"].clone();
        for p in s.as_object_mut().unwrap().values_mut() {
            let o = p.as_object_mut().unwrap();
            o.remove("plan_ms_median");
            o.remove("plan_ms_p99");
        }
        s
    };
    assert_eq!(strip(&a), strip(&b));
}

#[test]
fn bench_flies_an_exported_policy_and_refuses_a_truncated_one() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("tiny.onnx");
    let st = hestia()
        .args(["export", "--tiny", "--out"])
        .arg(&model)
        .status()
        .unwrap();
    assert!(st.success());
    let run = |model: &Path, out: &str| {
        hestia()
            .args([
                "bench",
                "--meshes",
                "procedural:objects",
                "--count",
                "1",
                "--planners",
                "policy",
                "--views",
                "3",
                "--positions",
                "centre",
                "--model",
            ])
            .arg(model)
            .arg("--out")
            .arg(dir.path().join(out))
            .output()
            .unwrap()
    };
    let ok = run(&model, "good");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let r: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("good/results.json")).unwrap(),
    )
    .unwrap();
    let s = &r["summary"]["policy"];
    assert_eq!(s["episodes"], 1, "{s}");
    assert_eq!(s["failures"], 0, "{s}");
    assert!(s["cr@30"].as_f64().unwrap() > 0.0, "{s}");

    let bytes = std::fs::read(&model).unwrap();
    let cut = dir.path().join("cut.onnx");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let bad = run(&cut, "bad");
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("cut.onnx") && err.contains("truncated or corrupt"),
        "{err}"
    );
}
