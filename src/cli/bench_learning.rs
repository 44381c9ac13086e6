//! `pushlearn bench learning`: the speed figures of the learning pipeline, in the build it is
//! run from (use `--release`): learning N simulated trials from scratch, trial by trial as the
//! service does (quantizers after every trial, machines rebuilt for the regions that changed),
//! then the latency of one-step and long-term predictions.
use std::hint::black_box;
use std::time::Instant;

use anyhow::Context;

use crate::experiments::push::random_trials;
use crate::learning::learner::Learner;
use crate::learning::params::LearnerParams;
use crate::sim::{ObjectKind, Physics, Simulator, TrackerNoise};
use crate::trial::Pose;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Trials to learn from scratch.
    #[arg(long, default_value_t = 500)]
    pub trials: usize,
    /// Predictions timed per kind.
    #[arg(long, default_value_t = 20_000)]
    pub predictions: usize,
    /// Seed of the simulated trials and of the learner.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The simulated scene (see `pushlearn sim`).
    #[arg(long, default_value = "fixed")]
    pub physics: Physics,
    /// Tracker noise on the object poses (the learner then filters them, and every one-step
    /// query's recent history too).
    #[arg(long)]
    pub noise: bool,
    /// Cap on the leaves: with few leaves every region soon learns from a full reservoir of
    /// `max_region_trials` trials, the cost of a service that has run for weeks.
    #[arg(long)]
    pub max_leaves: Option<usize>,
    /// Learner parameters as JSON (any subset of the fields of `LearnerParams`), to time a
    /// variant; `--seed` and `--max-leaves` override the file.
    #[arg(long, value_name = "FILE.json")]
    pub params: Option<std::path::PathBuf>,
}

/// CPU seconds (user + system) of this process so far: on a machine shared with other jobs
/// the wall clock overstates what the learner needs.
fn cpu_seconds() -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[k]
}

/// A hash of every region's serialised model (quantizers, machines, maps, rewards): two
/// builds that print the same value learnt the same thing, bit for bit (the JSON writes
/// floats round-trip exactly), which is how a speed-up is checked not to change results.
fn fingerprint(learner: &Learner) -> anyhow::Result<u64> {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for region in learner.regions() {
        for b in serde_json::to_vec(region.as_ref())? {
            h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    Ok(h)
}

mod erased {
    /// The length of a value's JSON, for the size figures.
    pub trait Json {
        fn json_len(&self) -> usize;
    }
    impl<T: serde::Serialize> Json for T {
        fn json_len(&self) -> usize {
            serde_json::to_vec(self).map_or(0, |v| v.len())
        }
    }
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.trials >= 20, "--trials must be at least 20");
    let sim = Simulator::new(ObjectKind::Polyflap, args.physics.config());
    let noise = args.noise.then(TrackerNoise::default);
    let started = Instant::now();
    let trials = random_trials(&sim, args.trials, args.seed, noise.as_ref());
    let validation = random_trials(&sim, 50, args.seed ^ 0xA5A5, noise.as_ref());
    let sim_seconds = started.elapsed().as_secs_f64();

    let mut params: LearnerParams = match &args.params {
        Some(path) => serde_json::from_str(&std::fs::read_to_string(path)?)?,
        None => LearnerParams::default(),
    };
    params.seed = args.seed;
    if let Some(m) = args.max_leaves {
        params.max_leaves = m;
    }
    params.validate().context("learner parameters")?;
    let mut learner = Learner::new(params);
    let started = Instant::now();
    let cpu0 = cpu_seconds();
    let mut quantizer_s = 0.0;
    let mut machine_s = 0.0;
    let mut rebuilt = 0;
    for t in &trials {
        let q = Instant::now();
        learner.learn(t.clone())?;
        quantizer_s += q.elapsed().as_secs_f64();
        let m = Instant::now();
        rebuilt += learner.rebuild_stale()?;
        machine_s += m.elapsed().as_secs_f64();
    }
    let learn_seconds = started.elapsed().as_secs_f64();
    let learn_cpu = cpu_seconds() - cpu0;
    let fingerprint = fingerprint(&learner)?;

    // One-step queries: a validation trial observed up to a random step (history of 2..=40).
    let mut queries: Vec<(Pose, usize, usize)> = Vec::new();
    for (k, t) in validation.iter().enumerate() {
        for end in 2..t.steps.len().min(41) {
            queries.push((t.motor_command, k, end));
        }
    }
    anyhow::ensure!(!queries.is_empty(), "validation trials are too short");
    let mut step_ns = Vec::with_capacity(args.predictions);
    for i in 0..args.predictions {
        let (m, k, end) = queries[i % queries.len()];
        let q = Instant::now();
        let steps = &validation[k].steps;
        let f = learner.predict_step_next(&m, &steps[..end], Some(&steps[end].finger));
        step_ns.push(q.elapsed().as_nanos() as f64);
        black_box(f.ok());
    }
    step_ns.sort_by(f64::total_cmp);

    // Long-term: 40-step finger paths.
    let mut long_ns = Vec::new();
    let paths: Vec<(Pose, Pose, Vec<Pose>)> = validation
        .iter()
        .filter(|t| t.steps.len() >= 41)
        .map(|t| {
            (
                t.motor_command,
                t.steps[0].object,
                t.steps[..41].iter().map(|s| s.finger).collect(),
            )
        })
        .collect();
    if !paths.is_empty() {
        for i in 0..(args.predictions / 10).max(100) {
            let (m, b0, finger) = &paths[i % paths.len()];
            let q = Instant::now();
            let f = learner.predict_trajectory(m, b0, finger);
            long_ns.push(q.elapsed().as_nanos() as f64);
            black_box(f.ok());
        }
        long_ns.sort_by(f64::total_cmp);
    }

    let steps: usize = trials.iter().map(|t| t.steps.len()).sum();
    println!(
        "simulated {} + 50 trials in {:.2} s",
        args.trials, sim_seconds
    );
    println!(
        "learnt {} trials ({} steps, {:.1} per trial) in {:.2} s ({:.2} s of CPU): quantizers {:.2} s, machines {:.2} s ({} rebuilds)",
        args.trials,
        steps,
        steps as f64 / args.trials as f64,
        learn_seconds,
        learn_cpu,
        quantizer_s,
        machine_s,
        rebuilt
    );
    println!("model fingerprint {fingerprint:016x} (FNV-1a of every region's JSON)");
    let (mut q_bytes, mut m_bytes, mut l_bytes, mut all_bytes) = (0, 0, 0, 0);
    for r in learner.regions() {
        let len = |v: &dyn erased::Json| v.json_len();
        q_bytes += len(&r.input_quantizer) + len(&r.output_quantizer);
        m_bytes += len(&r.trajectory) + len(&r.concept);
        l_bytes += len(&r.local_maps);
        all_bytes += len(r.as_ref());
    }
    println!(
        "model JSON {:.2} MB: quantizers {:.2} MB, machines {:.2} MB, local maps {:.2} MB",
        all_bytes as f64 / 1e6,
        q_bytes as f64 / 1e6,
        m_bytes as f64 / 1e6,
        l_bytes as f64 / 1e6
    );
    let leaves = learner.leaves();
    let sizes = |f: &dyn Fn(&crate::learning::model::RegionModel) -> Option<usize>| {
        let v: Vec<usize> = leaves
            .iter()
            .filter_map(|&r| learner.region(r).and_then(f))
            .collect();
        let mean = v.iter().sum::<usize>() as f64 / v.len().max(1) as f64;
        (mean, v.iter().copied().max().unwrap_or(0))
    };
    let (in_mean, in_max) = sizes(&|m| m.input_quantizer.as_ref().map(|q| q.len()));
    let (out_mean, out_max) = sizes(&|m| m.output_quantizer.as_ref().map(|q| q.len()));
    let (st_mean, st_max) = sizes(&|m| m.trajectory.as_ref().map(|q| q.n_states()));
    println!(
        "regions {}, machine states {} (per region mean {:.1}, max {}), input nodes mean {:.1} max {}, output nodes mean {:.1} max {}",
        leaves.len(),
        learner.machine_states(),
        st_mean,
        st_max,
        in_mean,
        in_max,
        out_mean,
        out_max
    );
    println!(
        "one-step prediction: median {:.1} µs, p99 {:.1} µs, mean {:.1} µs over {} calls",
        percentile(&step_ns, 0.5) / 1e3,
        percentile(&step_ns, 0.99) / 1e3,
        step_ns.iter().sum::<f64>() / step_ns.len() as f64 / 1e3,
        step_ns.len()
    );
    if long_ns.is_empty() {
        println!("long-term prediction: no validation trial has 41 steps");
    } else {
        println!(
            "40-step long-term prediction: median {:.1} µs, p99 {:.1} µs over {} calls",
            percentile(&long_ns, 0.5) / 1e3,
            percentile(&long_ns, 0.99) / 1e3,
            long_ns.len()
        );
    }
    Ok(())
}
