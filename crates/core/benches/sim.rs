//! Simulator speed: one trial (build the world, push, record until rest, label) for each object
//! over a fixed set of random actions. The target: ≥ 200 trials per second on one core,
//! i.e. ≤ 5 ms per trial. Run with `cargo bench --bench sim`.
use criterion::{Criterion, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use pushlearn_core::sim::{ObjectKind, SceneConfig, Simulator};

fn bench(c: &mut Criterion) {
    for kind in [ObjectKind::Polyflap, ObjectKind::Box] {
        let sim = Simulator::new(kind, SceneConfig::default());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let actions: Vec<_> = (0..36)
            .map(|_| sim.action_space().sample(&mut rng))
            .collect();
        let mut k = 0;
        c.bench_function(&format!("sim_trial_{}", kind.as_str()), |b| {
            b.iter(|| {
                let t = sim.run(&actions[k % actions.len()], k as u64);
                k += 1;
                std::hint::black_box(t)
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
