//! The thesis's synthetic quantization experiment (§4.2, Tables 2–3, Figs. 22–25): nine 2-D
//! Gaussian mixtures, clean and with uniform outliers, RobustGNG with the synthetic preset,
//! ten runs each on a fresh data set.
//!
//! The thesis describes distribution 1 exactly and the others only by cluster count, sample
//! count and "variances"; the concrete layouts below are ours. Reading of the bracketed
//! "variances" `[a, b]`: per-component *standard deviations* (with distribution 1's values,
//! this reading gives a per-component MSE of 0.032 against the thesis's 0.034, the variance
//! reading gives 0.16). Every cluster gets the same number of samples (the remainder goes to
//! the first clusters).
//!
//! | # | N | clusters | layout (centre: σ) |
//! |---|---|---|---|
//! | 1 | 800 | 5 | (0,2): 0.1/0.1, (0,1): 0.1/0.1, (2,0): 0.3/0.3, (−1,0): 0.2/0.1, (0,−1): 0.1/0.2 (thesis) |
//! | 2 | 1000 | 4 | square of side 1.5: (0,0) and (1.5,1.5) σ 0.1, (1.5,0) and (0,1.5) σ 0.01 |
//! | 3 | 1000 | 25 | 5×5 grid, spacing 1, σ 0.1 |
//! | 4 | 1000 | 25 | 5×5 grid, spacing 0.25, σ 0.01 |
//! | 5 | 1000 | 4 | a wide cluster (0,0) σ 0.1 beside three close tight ones (0.8,0), (1.1,0), (0.95,0.26) σ 0.01 |
//! | 6 | 1000 | 4 | a line: (0,0) σ 0.1, then (1,0), (2,0), (3,0) σ 0.01 |
//! | 7 | 1000 | 4 | a diamond: (0,1), (1,0), (0,−1) σ 0.01, (−1,0) σ 0.1 |
//! | 8 | 1000 | 4 | wide (0,0) and (2,0) σ 0.1 with tight (1,0.5) and (1,−0.5) σ 0.01 between them |
//! | 9 | 5000 | 121 | 11×11 grid, spacing 1, σ 0.1 (λ = 1000 as in the thesis) |
//!
//! Noise: each sample is, with probability 10% (distribution 1), 5% (distribution 9) or 9%
//! (the others), replaced by an outlier drawn uniformly from the bounding box of the cluster
//! centres widened by 3 σ_max on every side, so N stays as in the tables. Distribution 5 uses
//! κ = 1.2 as in the thesis. MSE is the mean squared Euclidean distance of the points (outliers
//! included) to their nearest prototype; "clusters found" is the number of prototypes.
use crate::quantize::{Params, Points, RobustGng};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution as _, Normal};
use serde::Serialize;
use std::time::Instant;

/// One Gaussian component: centre and per-axis standard deviation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cluster {
    pub center: [f64; 2],
    pub sigma: [f64; 2],
}

/// One of the thesis's nine synthetic distributions.
#[derive(Clone, Debug, PartialEq)]
pub struct Distribution {
    pub id: usize,
    pub samples: usize,
    pub clusters: Vec<Cluster>,
    /// Probability of an outlier in the noisy variant.
    pub outlier_rate: f64,
}

fn c(x: f64, y: f64, s: f64) -> Cluster {
    Cluster {
        center: [x, y],
        sigma: [s, s],
    }
}

fn grid(n: usize, spacing: f64, s: f64) -> Vec<Cluster> {
    let mut v = Vec::new();
    for i in 0..n {
        for j in 0..n {
            v.push(c(i as f64 * spacing, j as f64 * spacing, s));
        }
    }
    v
}

impl Distribution {
    /// Distribution `id` (1–9) as in the module table; `None` for other ids.
    pub fn thesis(id: usize) -> Option<Distribution> {
        let (samples, clusters, outlier_rate) = match id {
            1 => (
                800,
                vec![
                    c(0.0, 2.0, 0.1),
                    c(0.0, 1.0, 0.1),
                    c(2.0, 0.0, 0.3),
                    Cluster {
                        center: [-1.0, 0.0],
                        sigma: [0.2, 0.1],
                    },
                    Cluster {
                        center: [0.0, -1.0],
                        sigma: [0.1, 0.2],
                    },
                ],
                0.10,
            ),
            2 => (
                1000,
                vec![
                    c(0.0, 0.0, 0.1),
                    c(1.5, 1.5, 0.1),
                    c(1.5, 0.0, 0.01),
                    c(0.0, 1.5, 0.01),
                ],
                0.09,
            ),
            3 => (1000, grid(5, 1.0, 0.1), 0.09),
            4 => (1000, grid(5, 0.25, 0.01), 0.09),
            5 => (
                1000,
                vec![
                    c(0.0, 0.0, 0.1),
                    c(0.8, 0.0, 0.01),
                    c(1.1, 0.0, 0.01),
                    c(0.95, 0.26, 0.01),
                ],
                0.09,
            ),
            6 => (
                1000,
                vec![
                    c(0.0, 0.0, 0.1),
                    c(1.0, 0.0, 0.01),
                    c(2.0, 0.0, 0.01),
                    c(3.0, 0.0, 0.01),
                ],
                0.09,
            ),
            7 => (
                1000,
                vec![
                    c(0.0, 1.0, 0.01),
                    c(1.0, 0.0, 0.01),
                    c(0.0, -1.0, 0.01),
                    c(-1.0, 0.0, 0.1),
                ],
                0.09,
            ),
            8 => (
                1000,
                vec![
                    c(0.0, 0.0, 0.1),
                    c(2.0, 0.0, 0.1),
                    c(1.0, 0.5, 0.01),
                    c(1.0, -0.5, 0.01),
                ],
                0.09,
            ),
            9 => (5000, grid(11, 1.0, 0.1), 0.05),
            _ => return None,
        };
        Some(Distribution {
            id,
            samples,
            clusters,
            outlier_rate,
        })
    }

    /// All nine.
    pub fn all() -> Vec<Distribution> {
        (1..=9).filter_map(Distribution::thesis).collect()
    }

    /// The RobustGNG parameters the thesis used for this distribution.
    pub fn params(&self) -> Params {
        let mut p = Params::synthetic();
        if self.id == 9 {
            p.lambda = Some(1000);
        }
        if self.id == 5 {
            p.kappa = 1.2;
        }
        p
    }

    /// The box outliers are drawn from: centres' bounds widened by 3 σ_max.
    pub fn outlier_box(&self) -> ([f64; 2], [f64; 2]) {
        let smax = self
            .clusters
            .iter()
            .flat_map(|c| c.sigma)
            .fold(0.0f64, f64::max);
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for cl in &self.clusters {
            for k in 0..2 {
                lo[k] = lo[k].min(cl.center[k] - 3.0 * smax);
                hi[k] = hi[k].max(cl.center[k] + 3.0 * smax);
            }
        }
        (lo, hi)
    }

    /// A fresh data set: `samples` points, cluster by cluster in turn, each replaced by an
    /// outlier with probability `outlier_rate` when `noisy`.
    pub fn generate(&self, noisy: bool, rng: &mut ChaCha8Rng) -> Points {
        self.generate_labeled(noisy, rng).0
    }

    /// As [`Distribution::generate`], with a flag per point: `true` for an outlier.
    pub fn generate_labeled(&self, noisy: bool, rng: &mut ChaCha8Rng) -> (Points, Vec<bool>) {
        let (lo, hi) = self.outlier_box();
        let std = Normal::new(0.0, 1.0).expect("unit normal");
        let mut data = Vec::with_capacity(self.samples * 2);
        let mut outlier = Vec::with_capacity(self.samples);
        for i in 0..self.samples {
            let is_out = noisy && rng.random::<f64>() < self.outlier_rate;
            outlier.push(is_out);
            if is_out {
                data.push(rng.random_range(lo[0]..hi[0]));
                data.push(rng.random_range(lo[1]..hi[1]));
            } else {
                let cl = &self.clusters[i % self.clusters.len()];
                for k in 0..2 {
                    data.push(cl.center[k] + cl.sigma[k] * std.sample(rng));
                }
            }
        }
        (
            Points::new(2, data).expect("generated values are finite"),
            outlier,
        )
    }
}

/// The outcome of one run.
#[derive(Clone, Debug, Serialize)]
pub struct RunResult {
    pub distribution: usize,
    pub noisy: bool,
    pub run: usize,
    pub clusters_found: usize,
    /// MSE over all points, outliers included.
    pub mse: f64,
    /// MSE over the cluster points only (equal to `mse` on clean data).
    pub mse_clusters: f64,
    pub seconds: f64,
    pub epochs: usize,
    pub stable: bool,
}

/// Mean ± 1.96·s/√n of a sample (the thesis's confidence intervals).
pub fn mean_ci(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, 0.0);
    }
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, 1.96 * var.sqrt() / n.sqrt())
}

/// Seed of the data set and of the quantizer of run `run` of a distribution.
pub fn run_seeds(base: u64, dist: usize, noisy: bool, run: usize) -> (u64, u64) {
    let s = base
        .wrapping_mul(1_000_003)
        .wrapping_add(dist as u64 * 10_007 + noisy as u64 * 101 + run as u64);
    (s, s ^ 0x9e37_79b9_7f4a_7c15)
}

/// Run one distribution once; returns the result, the data and the quantizer (for plots).
/// `adapted`: fit with [`Params::auto`] (the defaults of `pushlearn quantize`) instead of the
/// thesis's parameters for the distribution.
pub fn run_once(
    d: &Distribution,
    noisy: bool,
    run: usize,
    base_seed: u64,
    adapted: bool,
) -> (RunResult, Points, RobustGng) {
    let (data_seed, gng_seed) = run_seeds(base_seed, d.id, noisy, run);
    let mut rng = ChaCha8Rng::seed_from_u64(data_seed);
    let (data, outlier) = d.generate_labeled(noisy, &mut rng);
    let params = if adapted {
        Params::auto(data.as_slice(), data.dim())
    } else {
        d.params()
    };
    let t0 = Instant::now();
    let q = RobustGng::fit(&data, &params, gng_seed).expect("valid preset and data");
    let seconds = t0.elapsed().as_secs_f64();
    let r = RunResult {
        distribution: d.id,
        noisy,
        run,
        clusters_found: q.len(),
        mse: q.mse(&data),
        mse_clusters: {
            let inliers: Vec<f64> = data
                .rows()
                .zip(&outlier)
                .filter(|(_, o)| !**o)
                .flat_map(|(r, _)| r.iter().copied())
                .collect();
            let inl = Points::new(2, inliers).expect("finite");
            q.mse(&inl)
        },
        seconds,
        epochs: q.epochs(),
        stable: q.epochs() < params.max_epochs,
    };
    (r, data, q)
}

/// One row of Table 2/3.
#[derive(Clone, Debug, Serialize)]
pub struct TableRow {
    pub distribution: usize,
    pub samples: usize,
    pub clusters: usize,
    pub found_mean: f64,
    pub found_ci: f64,
    pub runs_exact: usize,
    pub runs_within_one: usize,
    pub mse_mean: f64,
    pub mse_ci: f64,
    pub mse_clusters_mean: f64,
    pub mse_clusters_ci: f64,
    pub seconds_mean: f64,
    pub thesis_found: f64,
    pub thesis_mse: f64,
}

/// The thesis's Table 2 (clean) and 3 (noisy): (clusters found, MSE) per distribution.
pub fn thesis_values(id: usize, noisy: bool) -> (f64, f64) {
    const CLEAN: [(f64, f64); 9] = [
        (5.0, 0.034),
        (4.0, 0.016),
        (25.0, 0.028),
        (25.0, 0.0028),
        (3.56, 0.022),
        (4.0, 0.0015),
        (4.0, 0.0017),
        (4.0, 0.008),
        (121.0, 0.026),
    ];
    const NOISY: [(f64, f64); 9] = [
        (5.0, 0.037),
        (4.0, 0.020),
        (25.0, 0.030),
        (24.89, 0.0036),
        (2.0, 0.059),
        (4.0, 0.0022),
        (4.0, 0.0023),
        (4.0, 0.0049),
        (120.89, 0.03),
    ];
    if noisy { NOISY[id - 1] } else { CLEAN[id - 1] }
}

/// Summarise the runs of one distribution and variant.
pub fn table_row(d: &Distribution, noisy: bool, runs: &[RunResult]) -> TableRow {
    let found: Vec<f64> = runs.iter().map(|r| r.clusters_found as f64).collect();
    let mse: Vec<f64> = runs.iter().map(|r| r.mse).collect();
    let secs: Vec<f64> = runs.iter().map(|r| r.seconds).collect();
    let (fm, fc) = mean_ci(&found);
    let (mm, mc) = mean_ci(&mse);
    let msec: Vec<f64> = runs.iter().map(|r| r.mse_clusters).collect();
    let (cm, cc) = mean_ci(&msec);
    let natural = d.clusters.len();
    let (tf, tm) = thesis_values(d.id, noisy);
    TableRow {
        distribution: d.id,
        samples: d.samples,
        clusters: natural,
        found_mean: fm,
        found_ci: fc,
        runs_exact: runs.iter().filter(|r| r.clusters_found == natural).count(),
        runs_within_one: runs
            .iter()
            .filter(|r| r.clusters_found.abs_diff(natural) <= 1)
            .count(),
        mse_mean: mm,
        mse_ci: mc,
        mse_clusters_mean: cm,
        mse_clusters_ci: cc,
        seconds_mean: secs.iter().sum::<f64>() / secs.len().max(1) as f64,
        thesis_found: tf,
        thesis_mse: tm,
    }
}

/// Render a table in the thesis's layout plus our extra columns: runs with exactly the
/// natural count and within ±1 of it, the MSE over all points and over the cluster points
/// only ("MSE inl."), and the ratios of our MSE to the thesis's.
pub fn format_table(title: &str, rows: &[TableRow], runs: usize) -> String {
    let mut s = format!("{title}\n");
    s.push_str(&format!(
        "{:>4} {:>7} {:>8} {:>15} {:>6} {:>6} {:>19} {:>19} {:>7} | {:>7} {:>7} {:>7} {:>8}\n",
        "dist",
        "samples",
        "clusters",
        "found ±CI",
        "exact",
        "±1",
        "MSE ±CI",
        "MSE inl. ±CI",
        "s/run",
        "thesis",
        "th.MSE",
        "MSE/th",
        "inl./th"
    ));
    for r in rows {
        s.push_str(&format!(
            "{:>4} {:>7} {:>8} {:>15} {:>6} {:>6} {:>19} {:>19} {:>7.3} | {:>7} {:>7} {:>7.2} {:>8.2}\n",
            r.distribution,
            r.samples,
            r.clusters,
            format!("{:.2} ± {:.2}", r.found_mean, r.found_ci),
            format!("{}/{}", r.runs_exact, runs),
            format!("{}/{}", r.runs_within_one, runs),
            format!("{:.4} ± {:.4}", r.mse_mean, r.mse_ci),
            format!("{:.4} ± {:.4}", r.mse_clusters_mean, r.mse_clusters_ci),
            r.seconds_mean,
            r.thesis_found,
            r.thesis_mse,
            r.mse_mean / r.thesis_mse,
            r.mse_clusters_mean / r.thesis_mse
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generators_follow_the_tables() {
        for d in Distribution::all() {
            let (n, k) = (d.samples, d.clusters.len());
            let expected = [
                (800, 5),
                (1000, 4),
                (1000, 25),
                (1000, 25),
                (1000, 4),
                (1000, 4),
                (1000, 4),
                (1000, 4),
                (5000, 121),
            ];
            assert_eq!((n, k), expected[d.id - 1]);
            let mut rng = ChaCha8Rng::seed_from_u64(d.id as u64);
            let (p, out) = d.generate_labeled(true, &mut rng);
            assert_eq!(p.len(), n);
            let rate = out.iter().filter(|o| **o).count() as f64 / n as f64;
            assert!(
                (rate - d.outlier_rate).abs() < 0.04,
                "dist {}: {rate}",
                d.id
            );
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let (_, out) = d.generate_labeled(false, &mut rng);
            assert!(out.iter().all(|o| !o));
        }
        assert!(Distribution::thesis(10).is_none());
        assert_eq!(Distribution::thesis(5).unwrap().params().kappa, 1.2);
        assert_eq!(Distribution::thesis(9).unwrap().params().lambda, Some(1000));
    }

    #[test]
    fn confidence_interval() {
        let (m, c) = mean_ci(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        // s = sqrt(5/3), 1.96·s/2.
        assert!((c - 1.96 * (5.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-12);
        assert_eq!(mean_ci(&[3.0]), (3.0, 0.0));
    }
}
