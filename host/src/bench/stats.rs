//! The benchmark's statistics: per-episode values at a view, means per mesh first
//! (over positions and seeds) and then over meshes, and paired differences against a
//! baseline with bootstrap confidence intervals over meshes.
//!
//! Means per mesh first, so a mesh counts once whatever its number of positions and
//! seeds; pairing per mesh, so the spread between meshes (large: a garage is easier than
//! a tree) cancels and only the planners' difference is left.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Bootstrap resamples of the meshes for a confidence interval.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;

/// Mean of `xs`, `None` when empty.
pub fn mean(xs: impl IntoIterator<Item = f64>) -> Option<f64> {
    let (s, n) = xs
        .into_iter()
        .fold((0.0f64, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

/// The `q`-quantile (nearest rank) of `xs`, `None` when empty.
pub fn quantile(xs: &mut [f64], q: f64) -> Option<f64> {
    if xs.is_empty() {
        return None;
    }
    xs.sort_by(f64::total_cmp);
    let rank = ((q * xs.len() as f64).ceil() as usize).clamp(1, xs.len());
    Some(xs[rank - 1])
}

/// Per-mesh means of `values` (mesh name, value), by mesh name.
pub fn per_mesh<'a>(values: impl IntoIterator<Item = (&'a str, f64)>) -> BTreeMap<&'a str, f64> {
    let mut by: BTreeMap<&str, (f64, usize)> = BTreeMap::new();
    for (m, v) in values {
        let e = by.entry(m).or_default();
        e.0 += v;
        e.1 += 1;
    }
    by.into_iter()
        .map(|(m, (s, n))| (m, s / n as f64))
        .collect()
}

/// A paired comparison with the baseline: the mean of the per-mesh differences
/// (planner minus baseline) and its 95% bootstrap interval over meshes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Paired {
    /// The planner compared against.
    pub baseline: String,
    /// Mean per-mesh difference, in the metric's unit (percentage points for CR).
    pub mean_diff: f64,
    /// 95% percentile-bootstrap interval of `mean_diff`.
    pub ci95: [f64; 2],
    /// Meshes paired.
    pub meshes: usize,
}

impl Paired {
    /// Whether the interval excludes zero (the difference is not noise at 95%).
    pub fn separates(&self) -> bool {
        self.ci95[0] > 0.0 || self.ci95[1] < 0.0
    }
}

/// Pairs per-mesh means of a planner and the baseline on the meshes both have; `None`
/// with no common mesh. The resampling is seeded, so the interval is reproducible.
pub fn paired(
    planner: &BTreeMap<&str, f64>,
    baseline: &BTreeMap<&str, f64>,
    baseline_name: &str,
) -> Option<Paired> {
    let diffs: Vec<f64> = planner
        .iter()
        .filter_map(|(m, p)| baseline.get(m).map(|b| p - b))
        .collect();
    let mean_diff = mean(diffs.iter().copied())?;
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_b007);
    let n = diffs.len();
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| (0..n).map(|_| diffs[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    let lo = quantile(&mut means, 0.025)?;
    let hi = quantile(&mut means, 0.975)?;
    Some(Paired {
        baseline: baseline_name.to_string(),
        mean_diff,
        ci95: [lo, hi],
        meshes: n,
    })
}

/// A 95% normal-approximation band of the mean of `xs` (for the curves' bands):
/// `(mean, half width)`.
pub fn mean_band(xs: &[f64]) -> Option<(f64, f64)> {
    let m = mean(xs.iter().copied())?;
    if xs.len() < 2 {
        return Some((m, 0.0));
    }
    let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64;
    Some((m, 1.96 * (var / xs.len() as f64).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn means_count_each_mesh_once() {
        let v = [("a", 1.0), ("a", 3.0), ("a", 5.0), ("b", 10.0)];
        let m = per_mesh(v);
        assert_eq!((m["a"], m["b"]), (3.0, 10.0));
        assert_eq!(mean(m.into_values()), Some((3.0 + 10.0) / 2.0));
        assert_eq!(mean([]), None);
        assert_eq!(quantile(&mut [3.0, 1.0, 2.0], 0.5), Some(2.0));
        assert_eq!(quantile(&mut [], 0.5), None);
    }

    #[test]
    fn paired_intervals_separate_a_consistent_gain_and_not_noise() {
        let names: Vec<String> = (0..30).map(|i| format!("m{i}")).collect();
        let base: BTreeMap<&str, f64> = names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.as_str(), 50.0 + i as f64))
            .collect();
        // A gain of 1 point on every mesh, with +-0.5 of noise: separated.
        let better: BTreeMap<&str, f64> = base
            .iter()
            .enumerate()
            .map(|(i, (m, b))| (*m, b + 1.0 + if i % 2 == 0 { 0.5 } else { -0.5 }))
            .collect();
        let p = paired(&better, &base, "base").unwrap();
        assert!((p.mean_diff - 1.0).abs() < 1e-9);
        assert!(p.separates() && p.ci95[0] > 0.5 && p.ci95[1] < 1.5, "{p:?}");
        assert_eq!(p.meshes, 30);
        // Noise around zero: the interval holds zero.
        let same: BTreeMap<&str, f64> = base
            .iter()
            .enumerate()
            .map(|(i, (m, b))| (*m, b + if i % 2 == 0 { 2.0 } else { -2.0 }))
            .collect();
        let q = paired(&same, &base, "base").unwrap();
        assert!(!q.separates(), "{q:?}");
        // Reproducible.
        assert_eq!(paired(&same, &base, "base"), Some(q));
        // Only common meshes are paired.
        let one: BTreeMap<&str, f64> = [("m3", 0.0), ("zz", 9.0)].into_iter().collect();
        assert_eq!(paired(&one, &base, "base").unwrap().meshes, 1);
        assert_eq!(paired(&BTreeMap::new(), &base, "base"), None);
    }

    #[test]
    fn bands_shrink_with_agreement() {
        let (m, w) = mean_band(&[1.0, 1.0, 1.0]).unwrap();
        assert_eq!((m, w), (1.0, 0.0));
        let (_, w) = mean_band(&[0.0, 2.0, 0.0, 2.0]).unwrap();
        assert!(w > 0.5);
    }
}
