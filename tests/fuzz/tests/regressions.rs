//! Every input the fuzzers ever crashed, hung or ran out of memory on (kept under
//! `tests/fuzz/regressions/<target>/`), and every built-in seed, through its target on
//! the stable toolchain: a fixed fault stays fixed.

use hestia_fuzz::{TARGETS, seeds, target};

#[test]
fn every_kept_fuzz_finding_and_seed_runs_clean() {
    let dir = seeds::repo_root().join("tests/fuzz/regressions");
    let mut ran = 0;
    for t in TARGETS {
        let Ok(rd) = std::fs::read_dir(dir.join(t.name)) else {
            continue;
        };
        for e in rd.flatten() {
            let bytes = std::fs::read(e.path()).unwrap();
            eprintln!("{}: {}", t.name, e.path().display());
            (t.run)(&bytes);
            ran += 1;
        }
    }
    for s in seeds::built_in() {
        let t = target(s.target).unwrap_or_else(|| panic!("seed for unknown target {}", s.target));
        (t.run)(&s.bytes);
        ran += 1;
    }
    assert!(ran >= TARGETS.len(), "only {ran} inputs replayed");
}

#[test]
fn every_target_has_a_seed_and_a_cargo_fuzz_target() {
    let all = seeds::built_in();
    let fuzz = seeds::repo_root().join("tests/fuzz/fuzz");
    let manifest = std::fs::read_to_string(fuzz.join("Cargo.toml")).unwrap();
    for t in TARGETS {
        assert!(
            all.iter().any(|s| s.target == t.name),
            "no seed for {}",
            t.name
        );
        assert!(
            fuzz.join("fuzz_targets")
                .join(format!("{}.rs", t.name))
                .is_file()
                && manifest.contains(&format!("name = \"{}\"", t.name)),
            "no cargo-fuzz target {}",
            t.name
        );
    }
}
