//! `pushlearn experiment push`: the thesis's pushing experiment on simulated trials.
use std::path::PathBuf;

use anyhow::Context;

use crate::experiments::push::{CEILING_DRAWS, LearningMode, PushExperiment, format_table};
use crate::learning::params::LearnerParams;
use crate::learning::policy::Within;
use crate::learning::progress::RewardKind;
use crate::sim::{ObjectKind, Physics};

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum RewardArg {
    LearningProgress,
    NormErrorL,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum WithinArg {
    Uniform,
    Uncertain,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Training-set sizes (trials) at which the learners are evaluated, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "100,200,500")]
    pub trials: Vec<usize>,
    /// Learning modes, comma-separated: `online` (ε = 1, random actions) and/or `active`
    /// (ε-greedy on the regions' reward, see `--reward`).
    #[arg(long, value_delimiter = ',', default_value = "online,active")]
    pub mode: Vec<LearningMode>,
    /// Independent learners per mode (the thesis: 3).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Validation sets (the thesis: 10).
    #[arg(long, default_value_t = 10)]
    pub validation_sets: usize,
    /// Trials per validation set (the thesis: 500).
    #[arg(long, default_value_t = 500)]
    pub validation_trials: usize,
    /// Probability of a random action in active mode.
    #[arg(long, default_value_t = 0.3)]
    pub epsilon: f64,
    /// The reward active mode maximises: `learning-progress` (the decrease of a region's
    /// prequential error, with an exploration term) or the thesis's `norm-error-l`. Overrides
    /// the `--params` file.
    #[arg(long, value_enum)]
    pub reward: Option<RewardArg>,
    /// How active mode's greedy choice picks within its region: `uniform` (the thesis) or
    /// `uncertain` (the candidate whose outcome the nearest learnt pushes predict worst).
    /// Overrides the `--params` file.
    #[arg(long, value_enum)]
    pub within: Option<WithinArg>,
    /// Window half of the learning-progress reward (errors per half, w). Overrides `--params`.
    #[arg(long)]
    pub window: Option<usize>,
    /// Weight of the reward's exploration term (c). Overrides `--params`.
    #[arg(long)]
    pub exploration: Option<f64>,
    /// How many times denser the exploration term asks for pushes where the outcome is
    /// uncertain (κ; 0 turns it off). Overrides `--params`.
    #[arg(long)]
    pub uncertainty: Option<f64>,
    /// Split a region when it holds this many trials (φ, the thesis: 10).
    #[arg(long, default_value_t = 10)]
    pub phi: usize,
    /// Learner parameters as JSON (any subset of the fields of `LearnerParams`; the rest keep
    /// their defaults); `--phi` overrides the file.
    #[arg(long, value_name = "FILE.json")]
    pub params: Option<PathBuf>,
    /// Master seed: same seed, same results.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Add tracker noise (Gaussian jitter and rare outliers) to the object poses.
    #[arg(long)]
    pub noise: bool,
    /// The physics: `varied` per trial (friction, mass, payload, finger speed, start pose) or
    /// `fixed` (the thesis's scene).
    #[arg(long, default_value = "varied")]
    pub physics: Physics,
    /// The pushed object.
    #[arg(long, value_enum, default_value = "polyflap")]
    pub object: ObjectArg,
    /// Also score every decoding/anchoring variant of the learner (one-step and long-term).
    #[arg(long)]
    pub variants: bool,
    /// Print one JSON object `{"results": [...]}` instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write SVG figures (normErrorL and action frequencies per region, error against
    /// training-set size, predicted against true trajectories) into this directory.
    #[arg(long)]
    pub plots: Option<PathBuf>,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum ObjectArg {
    Polyflap,
    Box,
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    anyhow::ensure!(!args.trials.is_empty(), "--trials needs at least one size");
    anyhow::ensure!(
        args.trials.iter().all(|&n| n > 0),
        "--trials sizes must be positive"
    );
    anyhow::ensure!(args.repeats > 0, "--repeats must be at least 1");
    anyhow::ensure!(
        args.validation_sets > 0,
        "--validation-sets must be at least 1"
    );
    anyhow::ensure!(
        args.validation_trials > 0,
        "--validation-trials must be at least 1"
    );
    anyhow::ensure!(
        (0.0..=1.0).contains(&args.epsilon),
        "--epsilon must be between 0 and 1"
    );
    anyhow::ensure!(args.phi >= 2, "--phi must be at least 2");
    let mut params: LearnerParams = match &args.params {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?
        }
        None => LearnerParams::default(),
    };
    params.phi = args.phi;
    if let Some(r) = args.reward {
        params.policy.reward = match r {
            RewardArg::LearningProgress => RewardKind::LearningProgress,
            RewardArg::NormErrorL => RewardKind::NormErrorL,
        };
    }
    if let Some(w) = args.within {
        params.policy.within = match w {
            WithinArg::Uniform => Within::Uniform,
            WithinArg::Uncertain => Within::Uncertain,
        };
    }
    if let Some(w) = args.window {
        params.policy.progress.window = w;
    }
    if let Some(c) = args.exploration {
        params.policy.progress.exploration = c;
    }
    if let Some(k) = args.uncertainty {
        params.policy.progress.uncertainty = k;
    }
    params.validate().context("learner parameters")?;
    let experiment = PushExperiment {
        sizes: args.trials.clone(),
        modes: args.mode.clone(),
        repeats: args.repeats,
        validation_sets: args.validation_sets,
        validation_trials: args.validation_trials,
        epsilon: args.epsilon,
        seed: args.seed,
        noise: args.noise,
        physics: args.physics,
        object: match args.object {
            ObjectArg::Polyflap => ObjectKind::Polyflap,
            ObjectArg::Box => ObjectKind::Box,
        },
        params,
        variants: args.variants,
    };
    let report = experiment.run(|msg| eprintln!("{msg}"));
    if let Some(dir) = &args.plots {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        crate::experiments::push_plots::write_all(&report, dir)?;
        eprintln!("figures written to {}", dir.display());
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", format_table(&report.results));
        println!(
            "\nbehaviour from the action alone, at best (the majority of {CEILING_DRAWS} fresh simulations of each action of the first validation set): {:.4} wrong",
            report.oracle_misclass_behavior
        );
    }
    Ok(())
}
