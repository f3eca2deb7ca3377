//! `hestia bench` end to end: real runs over meshes the test writes, one of them broken
//! and one flat. The files parse, the summary has exactly the issue's keys (and none
//! beyond `--views`), the broken mesh is counted as failures without stopping the run,
//! the flat one is left out of the means, ceilings are computed then read from the
//! cache, and the results do not depend on `--jobs` or on the order of `--planners` or
//! of the manifest. Each episode's reconstruction is scored at the checkpoints (and
//! `--no-recon` leaves it out).

use std::path::Path;
use std::process::Command;

use serde_json::Value;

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
    // A plate 16 x 16 x 1: normalised to 8 m wide and 0.5 m tall, nothing above 1 m.
    let plate = "v 0 0 0\nv 16 0 0\nv 16 16 0\nv 0 16 0\nv 0 0 1\nv 16 0 1\nv 16 16 1\nv 0 16 1\n\
                 f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\n\
                 f 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n";
    std::fs::write(dir.join("plate.obj"), plate).unwrap();
}

/// A manifest listing `files` in that order.
fn manifest(dir: &Path, name: &str, files: &[&str]) -> std::path::PathBuf {
    let mut t = String::from("file\tcategory\tup\n");
    for f in files {
        t.push_str(&format!("{f}\tobject\tz\n"));
    }
    let p = dir.join(name);
    std::fs::write(&p, t).unwrap();
    p
}

fn hestia() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hestia"))
}

fn bench(meshes: &Path, out: &Path, cache: &Path, extra: &[&str]) -> Value {
    let status = hestia()
        .args([
            "bench",
            "--positions",
            "0,0;4,-4",
            "--seed",
            "9",
            "--eval-size",
            "60",
        ])
        .args(extra)
        .arg("--meshes")
        .arg(meshes)
        .arg("--out")
        .arg(out)
        .arg("--ceiling-cache")
        .arg(cache)
        .status()
        .unwrap();
    assert!(status.success(), "hestia bench failed: {status}");
    for f in ["results.json", "results.csv", "summary.md", "cr_curves.png"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap()
}

/// The summary keys at `views` views.
fn keys(views: usize) -> Vec<String> {
    let mut k: Vec<String> = [
        "ceiling_cr",
        "repeat_views",
        "fallback_views",
        "guarded_views",
        "stall_views",
        "look_around_views",
        "plan_ms_median",
        "plan_ms_p99",
        "episodes",
        "failures",
        "cr@50m",
        "cr@100m",
        "cr@200m",
        "flown_m",
        "flown_m_ci95",
        "crossing_transits",
        "crossing_transits_pct",
        "crossing_episodes",
        "crash_episodes",
        "straight_crossings",
        "closest_m_min",
        "closest_m_median",
    ]
    .map(String::from)
    .to_vec();
    for n in [5, 15, 30].into_iter().filter(|&n| n <= views) {
        for m in ["cr", "cr_1m", "face_cr", "point_cr"] {
            k.push(format!("{m}@{n}"));
        }
        // The reconstruction's (the TSDF mesh of the captures against the truth).
        for m in ["f", "precision", "recall"] {
            for d in ["5cm", "2cm"] {
                k.push(format!("{m}_{d}@{n}"));
            }
        }
    }
    if views >= 30 {
        for m in ["cd_cm", "cd_acc_cm", "cd_comp_cm", "auc", "cr_of_ceiling"] {
            k.push(format!("{m}@30"));
        }
    }
    k.sort();
    k
}

fn summary_keys(s: &Value) -> Vec<String> {
    let mut k: Vec<String> = s.as_object().unwrap().keys().cloned().collect();
    k.sort();
    k
}

/// The results without what depends on the clock or the command line.
fn strip(v: &Value) -> Value {
    let mut v = v.clone();
    let o = v.as_object_mut().unwrap();
    for k in ["command", "wall_s", "cost"] {
        o.remove(k);
    }
    for s in o["summary"].as_object_mut().unwrap().values_mut() {
        let s = s.as_object_mut().unwrap();
        s.remove("plan_ms_median");
        s.remove("plan_ms_p99");
    }
    for c in o["categories"].as_object_mut().unwrap().values_mut() {
        for s in c.as_object_mut().unwrap().values_mut() {
            let s = s.as_object_mut().unwrap();
            s.remove("plan_ms_median");
            s.remove("plan_ms_p99");
        }
    }
    for e in o["episodes"].as_array_mut().unwrap() {
        let e = e.as_object_mut().unwrap();
        e.remove("wall_s");
        e.remove("chamfer_ms");
        for v in e["views"].as_array_mut().unwrap() {
            let v = v.as_object_mut().unwrap();
            v.remove("plan_ms");
            v.remove("cost");
        }
    }
    for c in o["ceilings"].as_array_mut().unwrap() {
        let c = c.as_object_mut().unwrap();
        c.remove("wall_s");
        c.remove("cached");
    }
    v
}

#[test]
fn bench_reports_every_key_counts_failures_pairs_planners_and_does_not_depend_on_order_or_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let meshes = dir.path().join("meshes");
    std::fs::create_dir(&meshes).unwrap();
    write_meshes(&meshes);
    let cache = dir.path().join("cache");
    // One set of ceilings serves every run below (they cost most of this test's time).
    a_30_view_bench_reports_every_key(&meshes, &dir.path().join("thirty"), &cache);
    let one = manifest(&meshes, "one.tsv", &["arch.obj", "plate.obj", "broken.obj"]);
    let two = manifest(&meshes, "two.tsv", &["broken.obj", "arch.obj", "plate.obj"]);
    let common = ["--views", "6", "--seeds", "2"];
    let a = bench(
        &one,
        &dir.path().join("a"),
        &cache,
        &[
            &common[..],
            &["--planners", "orbit,frontier", "--jobs", "2"],
        ]
        .concat(),
    );
    let summary = a["summary"].as_object().unwrap();
    assert_eq!(summary.len(), 2);
    for (planner, s) in summary {
        assert_eq!(summary_keys(s), keys(6), "{planner}");
        assert_eq!(
            s["episodes"], 12,
            "{planner}: 3 meshes x 2 positions x 2 seeds"
        );
        assert_eq!(
            s["failures"], 4,
            "{planner}: the broken mesh at both positions"
        );
        let cr = s["cr@5"].as_f64().unwrap();
        let ceiling = s["ceiling_cr"].as_f64().unwrap();
        assert!(
            cr > 0.0 && cr < ceiling && ceiling <= 100.0,
            "{planner}: cr {cr}, ceiling {ceiling}"
        );
    }
    assert_eq!(a["excluded"], serde_json::json!(["plate"]));
    // Every planned view carries the route flown to it, from the view before.
    for e in a["episodes"].as_array().unwrap() {
        let views = e["views"].as_array().unwrap();
        for w in views.windows(2) {
            let route = w[1]["route"].as_array().unwrap();
            assert!(route.len() >= 2, "{}", w[1]);
            for (k, p) in [(0, &w[0]), (route.len() - 1, &w[1])] {
                for i in 0..3 {
                    assert_eq!(route[k][i], p["pose"][i], "{e}");
                }
            }
        }
        if let Some(v) = views.first() {
            assert_eq!(v["route"], serde_json::json!([]));
            assert!(v["closest_m"].is_null());
        }
    }
    // The summary's transit counts are the views' (every episode, the plate's included).
    for (planner, s) in summary {
        let views: Vec<&Value> = a["episodes"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e["planner"] == planner.as_str())
            .flat_map(|e| e["views"].as_array().unwrap().iter().skip(1))
            .collect();
        let count = |k: &str| {
            views
                .iter()
                .filter(|v| v[k].as_u64().map_or(v[k] == true, |n| n > 0))
                .count() as f64
        };
        assert_eq!(s["crossing_transits"], count("crossings"), "{planner}");
        assert_eq!(
            s["straight_crossings"],
            count("straight_crosses"),
            "{planner}"
        );
        assert_eq!(s["crossing_transits"], 0.0, "{planner}: routes keep clear");
        let flown: f64 = views.iter().map(|v| v["route_m"].as_f64().unwrap()).sum();
        assert!(flown > 0.0, "{planner}");
    }
    let failed: Vec<&Value> = a["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| !e["failure"].is_null())
        .collect();
    assert_eq!(failed.len(), 8);
    assert!(
        failed
            .iter()
            .all(|e| e["failure"].as_str().unwrap().contains("broken")),
        "reason names the file"
    );
    let p = &a["paired"]["orbit"]["cr@5"];
    assert_eq!(p["baseline"], "frontier");
    let (lo, hi) = (
        p["ci95"][0].as_f64().unwrap(),
        p["ci95"][1].as_f64().unwrap(),
    );
    let d = p["mean_diff"].as_f64().unwrap();
    assert!(lo <= d && d <= hi, "{p}");
    assert!(
        a["paired"].get("frontier").is_none(),
        "the baseline is not paired with itself"
    );
    // The arch's from the 30-view run; the plate's computed here.
    let ceilings = a["ceilings"].as_array().unwrap();
    assert!(
        ceilings.iter().any(|c| c["mesh"] == "plate"),
        "{ceilings:?}"
    );
    for c in ceilings {
        assert_eq!(c["cached"], c["mesh"] == "arch", "{c}");
    }
    // Other order of planners and of the manifest, one job, ceilings from the cache:
    // the same results.
    let b = bench(
        &two,
        &dir.path().join("b"),
        &cache,
        &[
            &common[..],
            &["--planners", "frontier,orbit", "--jobs", "1"],
        ]
        .concat(),
    );
    assert!(
        b["ceilings"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["cached"] == true)
    );
    assert_eq!(strip(&a), strip(&b));
}

/// A 30-view run of the arch alone reports every key (and leaves its ceilings cached).
fn a_30_view_bench_reports_every_key(meshes: &Path, out: &Path, cache: &Path) {
    let r = bench(
        &manifest(meshes, "arch.tsv", &["arch.obj"]),
        out,
        cache,
        &["--views", "30", "--seeds", "1", "--planners", "frontier"],
    );
    let s = &r["summary"]["frontier"];
    assert_eq!(summary_keys(s), keys(30));
    let (cd, acc, comp) = (
        s["cd_cm@30"].as_f64().unwrap(),
        s["cd_acc_cm@30"].as_f64().unwrap(),
        s["cd_comp_cm@30"].as_f64().unwrap(),
    );
    assert!(
        (cd - acc - comp).abs() < 1e-3 && acc > 0.0 && comp > 0.0,
        "{s}"
    );
    let of = s["cr_of_ceiling@30"].as_f64().unwrap();
    assert!(of > 50.0 && of <= 101.0, "{s}");
    // The reconstruction of 30 views of the arch: most of it within 5 cm, less within
    // 2 cm; more views never lose much of it (a TSDF's average can move a little).
    assert_eq!(r["recon_voxel_m"], 0.02);
    let g = |k: &str| s[k].as_f64().unwrap();
    assert!(g("f_5cm@30") > 80.0 && g("f_5cm@30") <= 100.0, "{s}");
    assert!(
        g("f_2cm@30") <= g("f_5cm@30") && g("f_2cm@30") > 30.0,
        "{s}"
    );
    assert!(g("precision_5cm@30") > 90.0, "{s}");
    assert!(g("recall_5cm@30") + 5.0 > g("recall_5cm@5"), "{s}");
    let f = 2.0 * g("precision_5cm@30") * g("recall_5cm@30")
        / (g("precision_5cm@30") + g("recall_5cm@30"));
    // The mean of per-episode F-scores, not the F of the mean shares: close, not equal.
    assert!((f - g("f_5cm@30")).abs() < 5.0, "{f} {s}");
    // Scored at the checkpoints only.
    let views = r["episodes"][0]["views"].as_array().unwrap();
    let scored: Vec<u64> = views
        .iter()
        .filter(|v| v.get("recon").is_some())
        .map(|v| v["view"].as_u64().unwrap())
        .collect();
    assert_eq!(scored, [5, 15, 30]);
    assert!(
        r["ceilings"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["cached"] == false)
    );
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
                "5",
                "--seeds",
                "1",
                "--positions",
                "centre",
                "--no-ceiling",
                "--eval-size",
                "60",
                "--no-recon",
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
    assert!(s["cr@5"].as_f64().unwrap() > 0.0, "{s}");
    assert!(s["cr@15"].is_null() && s["ceiling_cr"].is_null(), "{s}");
    assert_eq!(s["fallback_views"], 0.0, "{s}");
    // `--no-recon`: no reconstruction, no F-score keys.
    assert!(
        r["recon_voxel_m"].is_null() && s["f_5cm@5"].is_null(),
        "{s}"
    );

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
