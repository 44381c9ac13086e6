//! `pushlearn sim`: random pushes in the rapier3d scene, written as JSON lines (one trial per
//! line, each a valid body for `POST /v1/scenes/{scene}/trials`), with a summary and optional
//! SVG drawings.
//!
//! Randomness: one ChaCha8 stream seeded with `--seed` draws, per trial, the action and a trial
//! seed; the trial seed drives the simulator's start jitter and physics (in the varied scene)
//! and, offset, the tracker noise. Same seed and options, same bytes.
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::sim::render::render_svg;
use crate::sim::{ObjectKind, Physics, SceneConfig, Simulator, TrackerNoise};
use crate::trial::{Behavior, Trial};

#[derive(Args, Debug, Clone)]
pub struct SimArgs {
    /// The object: polyflap or box.
    #[arg(long, default_value = "polyflap")]
    pub object: ObjectKind,
    /// Number of random pushes.
    #[arg(long, default_value_t = 100)]
    pub trials: usize,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Add tracker noise to the object poses (Gaussian plus rare outliers).
    #[arg(long)]
    pub noise: bool,
    /// Output file, one trial per line (JSON).
    #[arg(long)]
    pub output: PathBuf,
    /// Write an SVG drawing of each trial into this directory.
    #[arg(long)]
    pub render: Option<PathBuf>,
    /// Print the summary as JSON on stdout (it always goes to stderr as text).
    #[arg(long)]
    pub summary: bool,
    /// The physics: `varied` draws friction, mass, payload, finger speed and start pose per
    /// trial (outcomes near the behaviour boundaries become uncertain); `fixed` is the thesis's
    /// scene, where the start pose alone decides the behaviour.
    #[arg(long, default_value = "varied")]
    pub physics: Physics,
    /// Scene configuration (JSON, any subset of the fields of SceneConfig, laid over
    /// `--physics`'s scene).
    #[arg(long)]
    pub scene_config: Option<PathBuf>,
    /// Tracker noise parameters (JSON, any subset of TrackerNoise's fields); implies --noise.
    #[arg(long)]
    pub noise_config: Option<PathBuf>,
}

/// What a run produced, for people (stderr) and programs (`--summary`).
#[derive(Clone, Debug, Serialize)]
pub struct SimSummary {
    pub object: ObjectKind,
    pub trials: usize,
    /// Trials per behaviour, by name.
    pub behaviors: std::collections::BTreeMap<String, usize>,
    /// Behaviour counts per start pose: `[sliding, flipping, tilting]`.
    pub by_start_pose: Vec<[usize; 3]>,
    pub steps_min: usize,
    pub steps_mean: f64,
    pub steps_max: usize,
    /// Deepest any object corner went below the table top at a recorded step (mm), before noise.
    pub max_sink_mm: f64,
    /// Whether every recorded pose is finite.
    pub all_finite: bool,
    pub seconds: f64,
    pub trials_per_second: f64,
    /// CPU time of the simulating thread (Linux only, else absent): on a machine shared with
    /// other jobs this, not the wall clock, says what one core can do.
    pub cpu_seconds: Option<f64>,
    pub trials_per_cpu_second: Option<f64>,
}

impl SimSummary {
    fn text(&self) -> String {
        let total = self.trials.max(1) as f64;
        let mut s = format!("{} trials of {}: ", self.trials, self.object.as_str());
        let parts: Vec<String> = Behavior::ALL
            .iter()
            .map(|b| {
                let c = self.behaviors.get(b.as_str()).copied().unwrap_or(0);
                format!("{} {} ({:.1}%)", b.as_str(), c, 100.0 * c as f64 / total)
            })
            .collect();
        s.push_str(&parts.join(", "));
        s.push_str(&format!(
            "\nsteps per trial: min {} mean {:.1} max {}\nmax sink {:.3} mm, all poses finite: {}\n{:.2} s, {:.1} trials/s (one thread, simulation only)\n",
            self.steps_min,
            self.steps_mean,
            self.steps_max,
            self.max_sink_mm,
            self.all_finite,
            self.seconds,
            self.trials_per_second
        ));
        if let (Some(c), Some(r)) = (self.cpu_seconds, self.trials_per_cpu_second) {
            s.push_str(&format!("{c:.2} s of CPU, {r:.1} trials per CPU second\n"));
        }
        s.push_str("by start pose [sliding flipping tilting]:");
        for (k, c) in self.by_start_pose.iter().enumerate() {
            if k % 6 == 0 {
                s.push('\n');
            }
            s.push_str(&format!(" {k:2}:{:3}{:3}{:3}", c[0], c[1], c[2]));
        }
        s.push('\n');
        s
    }
}

/// Simulates `n` random trials; returns them with the summary (timing covers simulation only).
pub fn simulate(
    sim: &Simulator,
    n: usize,
    seed: u64,
    noise: Option<&TrackerNoise>,
) -> (Vec<Trial>, SimSummary) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut trials = Vec::with_capacity(n);
    let mut by_start = vec![[0usize; 3]; sim.action_space().start_poses()];
    let mut max_sink: f64 = 0.0;
    let mut all_finite = true;
    let mut sim_time = 0.0;
    let cpu0 = thread_cpu_seconds();
    for _ in 0..n {
        let action = sim.action_space().sample(&mut rng);
        let trial_seed: u64 = rng.random();
        let t0 = Instant::now();
        let mut trial = sim.run(&action, trial_seed);
        sim_time += t0.elapsed().as_secs_f64();
        for s in &trial.steps {
            all_finite &= s.object.iter().chain(&s.finger).all(|v| v.is_finite());
            max_sink = max_sink.max(sim.sink_depth(&s.object));
        }
        if let Some(b) = trial.behavior {
            by_start[action.start_pose][b.index()] += 1;
        }
        if let Some(noise) = noise {
            let mut nrng = ChaCha8Rng::seed_from_u64(trial_seed ^ 0x6e6f_6973_6521_0001);
            noise.apply(&mut trial, &mut nrng);
        }
        trials.push(trial);
    }
    let cpu = match (cpu0, thread_cpu_seconds()) {
        (Some(a), Some(b)) if b > a => Some(b - a),
        _ => None,
    };
    let mut behaviors = std::collections::BTreeMap::new();
    for b in Behavior::ALL {
        behaviors.insert(b.as_str().to_string(), 0);
    }
    for t in &trials {
        if let Some(b) = t.behavior {
            *behaviors.entry(b.as_str().to_string()).or_insert(0) += 1;
        }
    }
    let lens: Vec<usize> = trials.iter().map(|t| t.steps.len()).collect();
    let summary = SimSummary {
        object: sim.kind(),
        trials: n,
        behaviors,
        by_start_pose: by_start,
        steps_min: lens.iter().copied().min().unwrap_or(0),
        steps_mean: lens.iter().sum::<usize>() as f64 / n.max(1) as f64,
        steps_max: lens.iter().copied().max().unwrap_or(0),
        max_sink_mm: max_sink * 1000.0,
        all_finite,
        seconds: sim_time,
        trials_per_second: if sim_time > 0.0 {
            n as f64 / sim_time
        } else {
            0.0
        },
        cpu_seconds: cpu,
        trials_per_cpu_second: cpu.map(|c| n as f64 / c),
    };
    (trials, summary)
}

/// CPU time consumed by the calling thread so far, from Linux's schedstat (nanoseconds on
/// CPU). It includes the small bookkeeping around each simulation (labelling, noise).
fn thread_cpu_seconds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

fn read_json<T: serde::de::DeserializeOwned>(path: &PathBuf, what: &str) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading {what} {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| {
        format!(
            "{what} {} is not valid (check field names and types)",
            path.display()
        )
    })
}

pub fn run(args: SimArgs) -> anyhow::Result<()> {
    let cfg: SceneConfig = match &args.scene_config {
        Some(p) => {
            let overrides: serde_json::Value = read_json(p, "scene configuration")?;
            args.physics
                .config()
                .with_overrides(overrides)
                .with_context(|| {
                    format!(
                        "scene configuration {} is not valid (check field names and types)",
                        p.display()
                    )
                })?
        }
        None => args.physics.config(),
    };
    cfg.validate()?;
    let noise: Option<TrackerNoise> = match (&args.noise_config, args.noise) {
        (Some(p), _) => Some(read_json(p, "noise configuration")?),
        (None, true) => Some(TrackerNoise::default()),
        (None, false) => None,
    };
    if args.trials == 0 {
        bail!("--trials must be at least 1");
    }
    let sim = Simulator::new(args.object, cfg);
    let (trials, summary) = simulate(&sim, args.trials, args.seed, noise.as_ref());

    let file = File::create(&args.output)
        .with_context(|| format!("creating {}", args.output.display()))?;
    let mut out = BufWriter::new(file);
    for t in &trials {
        serde_json::to_writer(&mut out, t)?;
        out.write_all(b"\n")?;
    }
    out.flush()
        .with_context(|| format!("writing {}", args.output.display()))?;

    if let Some(dir) = &args.render {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        for (k, t) in trials.iter().enumerate() {
            let title = match &t.action {
                Some(a) => format!(
                    "trial {k}: {} start pose {} angle {:.1}°: {}",
                    args.object.as_str(),
                    a.start_pose,
                    a.angle_deg,
                    t.behavior.map_or("unlabelled", |b| b.as_str())
                ),
                None => format!("trial {k}"),
            };
            let svg = render_svg(t, sim.cuboids(), sim.config().finger_radius, &title);
            let path = dir.join(format!("trial_{k:05}.svg"));
            std::fs::write(&path, svg).with_context(|| format!("writing {}", path.display()))?;
        }
    }

    eprint!("{}", summary.text());
    if args.summary {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    }
    Ok(())
}
