//! The shipped policy's outputs on fixed inputs, as recorded in
//! `models/hestia-default.golden.json` (onnxruntime on x86_64 wrote the shipped file; the
//! file names what computed it). tract picks other kernels on other CPUs (NEON
//! on aarch64): the same test, cross-built and run under qemu by `scripts/pi.sh`, proves
//! the Pi's build computes what the host's does. `tests/python/test_onnx_policy.py`
//! checks the file against onnxruntime, so it is not merely tract agreeing with itself.
//!
//! After the model changes: `HESTIA_BLESS=1 cargo test -p hestia-firmware golden` on an
//! x86_64 host rewrites the file from tract's outputs (the Python test then checks them
//! against onnxruntime).

use std::path::{Path, PathBuf};

use hestia_core::observation::{CANDIDATE_FEATURES, CANDIDATES, GRID_CHANNELS, POSE_LEN};
use hestia_core::rng::SplitMix64;
use serde::{Deserialize, Serialize};

use super::PolicyModel;
use crate::models::store::sha256_of;

/// How far another build's outputs may part from the recorded ones.
const TOLERANCE: f32 = 1e-4;
/// The seed of the inputs' stream: the core's SplitMix64, 24 bits a float, so every
/// input is exact in f32 and the Python check regenerates them bit for bit.
const SEED: u64 = 0x6e57_1a00;

fn fill(rng: &mut SplitMix64, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..n).map(|_| rng.range(lo, hi)).collect()
}

#[derive(Debug, Serialize, Deserialize)]
struct Golden {
    /// The model these outputs are of (hex SHA-256 of the file).
    model_sha256: String,
    /// Where the outputs were computed.
    computed_by: String,
    seed: u64,
    look_at: Vec<f32>,
    scores: Vec<f32>,
}

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

#[test]
fn the_shipped_policy_computes_the_recorded_outputs() {
    let shipped = models().join("hestia-default.onnx");
    let bytes = std::fs::read(&shipped).expect("the shipped model");
    let sha = sha256_of(&shipped).expect("the shipped model");
    let model = PolicyModel::from_bytes(&bytes, crate::planners::G).expect("it loads");
    let (g, s) = (model.info().grid_size, model.info().image_size);
    let mut rng = SplitMix64::new(SEED);
    let grid = fill(&mut rng, GRID_CHANNELS * g * g * g, 0.0, 1.0);
    let image = fill(&mut rng, s * s, 0.0, 1.0);
    let pose: [f32; POSE_LEN] = fill(&mut rng, POSE_LEN, -1.0, 1.0).try_into().expect("6");
    let candidates = fill(&mut rng, CANDIDATES * CANDIDATE_FEATURES, -1.0, 1.0);
    let out = model
        .run(&grid, &image, &pose, &candidates)
        .expect("inference");

    let path = models().join("hestia-default.golden.json");
    if std::env::var_os("HESTIA_BLESS").is_some() {
        assert_eq!(
            std::env::consts::ARCH,
            "x86_64",
            "the recorded outputs are the host build's"
        );
        let g = Golden {
            model_sha256: sha,
            computed_by: format!("tract on {}", std::env::consts::ARCH),
            seed: SEED,
            look_at: out.look_at.to_vec(),
            scores: out.scores.to_vec(),
        };
        let text = serde_json::to_string_pretty(&g).expect("serialise") + "\n";
        std::fs::write(&path, text).expect("write the golden file");
        return;
    }
    let text = std::fs::read_to_string(&path).expect("models/hestia-default.golden.json");
    let want: Golden = serde_json::from_str(&text).expect("golden JSON");
    assert_eq!(
        want.model_sha256, sha,
        "the golden file is of another model: rerun with HESTIA_BLESS=1 on x86_64"
    );
    assert_eq!(want.seed, SEED);
    assert_eq!(want.scores.len(), out.scores.len());
    let worst = want
        .look_at
        .iter()
        .zip(&out.look_at)
        .chain(want.scores.iter().zip(&out.scores))
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    println!(
        "{}: largest difference from the {} outputs {worst:.2e}",
        std::env::consts::ARCH,
        want.computed_by
    );
    assert!(
        worst <= TOLERANCE,
        "outputs part by {worst:e} > {TOLERANCE:e}"
    );
}
