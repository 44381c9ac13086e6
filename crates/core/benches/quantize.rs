//! RobustGNG speed (release): distribution 9 of the thesis (5000 points, 121 clusters)
//! trained to stability, and the cost of one presented sample (Algorithm 2's inner step:
//! winner search, Eqs. 9–14 updates, edge aging) and of one `quantize` call at M = 10, 100,
//! 1000 nodes in d = 2 and 18 dimensions.
//!
//! `cargo bench --bench quantize`; filter with e.g. `cargo bench --bench quantize -- present`.
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use pushlearn_core::experiments::synthetic::Distribution;
use pushlearn_core::quantize::{Params, Points, RobustGng};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::time::{Duration, Instant};

fn fit_distribution_9(c: &mut Criterion) {
    let d = Distribution::thesis(9).expect("distribution 9");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let data = d.generate(false, &mut rng);
    let params = d.params();
    let mut g = c.benchmark_group("fit");
    g.sample_size(10).measurement_time(Duration::from_secs(40));
    let mut seed = 0;
    g.bench_function("distribution_9_clean_to_stability", |b| {
        b.iter(|| {
            seed += 1;
            let q = RobustGng::fit(&data, &params, seed).expect("fit");
            assert_eq!(q.len(), 121);
            black_box(q.len())
        })
    });
    g.finish();
}

fn uniform(n: usize, dim: usize, rng: &mut ChaCha8Rng) -> Points {
    Points::new(dim, (0..n * dim).map(|_| rng.random::<f64>()).collect()).expect("finite")
}

fn per_sample(c: &mut Criterion) {
    let mut g = c.benchmark_group("present_sample");
    g.measurement_time(Duration::from_secs(3));
    for dim in [2usize, 18] {
        for m in [10usize, 100, 1000] {
            let mut rng = ChaCha8Rng::seed_from_u64((dim * 7919 + m) as u64);
            let protos = uniform(m, dim, &mut rng);
            let data = uniform(4096, dim, &mut rng);
            let base = RobustGng::from_prototypes(&protos, &Params::synthetic(), 0).expect("q");
            g.bench_with_input(
                BenchmarkId::new(format!("d{dim}"), m),
                &(base, data),
                |b, (base, data)| {
                    b.iter_custom(|iters| {
                        let mut q = base.clone();
                        let t0 = Instant::now();
                        for i in 0..iters as usize {
                            black_box(q.present_sample(data.row(i % data.len())));
                        }
                        t0.elapsed()
                    })
                },
            );
        }
    }
    g.finish();

    let mut g = c.benchmark_group("quantize");
    g.measurement_time(Duration::from_secs(2));
    for dim in [2usize, 18] {
        for m in [10usize, 100, 1000] {
            let mut rng = ChaCha8Rng::seed_from_u64((dim * 31 + m) as u64);
            let protos = uniform(m, dim, &mut rng);
            let data = uniform(1024, dim, &mut rng);
            let q = RobustGng::from_prototypes(&protos, &Params::synthetic(), 0).expect("q");
            let mut i = 0;
            g.bench_function(BenchmarkId::new(format!("d{dim}"), m), |b| {
                b.iter(|| {
                    i = (i + 1) % data.len();
                    black_box(q.quantize(data.row(i)))
                })
            });
        }
    }
    g.finish();
}

/// The learner's use: a region's 18-D input quantizer, warm-started after its data set grew
/// by one trial (40 points) — 40 clusters of 50 points, the robot-input preset.
fn refit_after_one_trial(c: &mut Criterion) {
    use rand_distr::{Distribution as _, Normal};
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let noise = Normal::new(0.0, 0.05).expect("normal");
    let centres: Vec<Vec<f64>> = (0..40)
        .map(|_| (0..18).map(|_| rng.random_range(-1.5..1.5)).collect())
        .collect();
    let sample = |n: usize, rng: &mut ChaCha8Rng| {
        let mut v = Vec::new();
        for i in 0..n {
            for x in &centres[i % 40] {
                v.push(x + noise.sample(rng));
            }
        }
        Points::new(18, v).expect("finite")
    };
    let data = sample(2000, &mut rng);
    let q = RobustGng::fit(&data, &Params::robot_input(), 1).expect("fit");
    let mut grown = data.clone();
    grown.extend(&sample(40, &mut rng)).expect("same dim");
    let mut g = c.benchmark_group("refit");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    g.bench_function(format!("d18_{}nodes_2000_plus_40_points", q.len()), |b| {
        b.iter(|| {
            let mut w = q.clone();
            black_box(w.refit(&grown).expect("refit"))
        })
    });
    g.finish();
}

criterion_group!(
    benches,
    per_sample,
    refit_after_one_trial,
    fit_distribution_9
);
criterion_main!(benches);
