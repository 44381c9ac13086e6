//! The thesis's pushing experiment (§6.2.2–6.2.3, Fig. 38, Tables 7, 9, 11, 12): learn from
//! simulated polyflap pushes, online (ε = 1, random actions) or active (ε-greedy on the
//! regions' reward: learning progress by default, normErrorL as in the thesis; within the
//! chosen region uniform, or with `policy.within = uncertain` where the learnt pushes' outcomes
//! say least, [`crate::learning::uncertainty`]), trial by trial as the service does (quantizers after every trial,
//! machines rebuilt for the regions that changed), and evaluate at given training-set sizes on
//! fresh validation sets.
//!
//! The validation sets are simulated once from their own seeds and shared by every mode and
//! repeat, so that differences between modes are differences of the learners. Each figure is
//! the mean over (repeat × validation set) with the thesis's interval 1.96·s/√n.
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::features::{self, FeatureScaling, LabelThresholds};
use crate::learning::evaluate::{
    EvalOptions, Evaluation, LONG_VARIANTS, References, STEP_VARIANTS, evaluate_with, variant_name,
};
use crate::learning::learner::Learner;
use crate::learning::params::LearnerParams;
use crate::learning::policy::{self, Within};
use crate::learning::stats::{Misclassification, Tail, mean_ci};
use crate::learning::uncertainty::OutcomeMemory;
use crate::parallel::map_pulled;
use crate::sim::{ObjectKind, Physics, Simulator, TrackerNoise};
use crate::trial::{Action, Behavior, Pose, Trial};

/// How the next action is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum LearningMode {
    /// ε = 1: random actions (the thesis's online incremental learning).
    Online,
    /// ε-greedy on the regions' reward (learning progress by default; the thesis used normErrorL).
    Active,
}

impl LearningMode {
    pub fn as_str(self) -> &'static str {
        match self {
            LearningMode::Online => "online",
            LearningMode::Active => "active",
        }
    }
}

/// What one run of the experiment is asked to do.
#[derive(Clone, Debug)]
pub struct PushExperiment {
    pub sizes: Vec<usize>,
    pub modes: Vec<LearningMode>,
    pub repeats: usize,
    pub validation_sets: usize,
    pub validation_trials: usize,
    pub epsilon: f64,
    pub seed: u64,
    pub noise: bool,
    pub object: ObjectKind,
    /// Varied physics per trial (the default) or the thesis's fixed scene.
    pub physics: Physics,
    pub params: LearnerParams,
    /// Also score every decoding/anchoring variant (slower).
    pub variants: bool,
}

/// One row of the results: a training-set size and a mode.
#[derive(Clone, Debug, Serialize)]
pub struct PushResult {
    pub trials: usize,
    pub mode: LearningMode,
    pub nrmse_step: f64,
    pub nrmse_step_ci: f64,
    pub nrmse_long: f64,
    pub nrmse_long_ci: f64,
    pub persistence_step: f64,
    pub persistence_long: f64,
    pub velocity_step: f64,
    pub position_mm_step: f64,
    pub orientation_deg_step: f64,
    pub position_mm_long: f64,
    pub orientation_deg_long: f64,
    pub persistence_position_mm_step: f64,
    pub persistence_orientation_deg_step: f64,
    pub position_mm_step_ci: f64,
    pub position_mm_long_ci: f64,
    pub orientation_deg_step_ci: f64,
    pub orientation_deg_long_ci: f64,
    /// One-step without the finger's next pose.
    pub position_mm_step_without_next: f64,
    pub orientation_deg_step_without_next: f64,
    pub persistence_position_mm_long: f64,
    pub persistence_orientation_deg_long: f64,
    pub velocity_position_mm_step: f64,
    pub velocity_orientation_deg_step: f64,
    /// The k-NN (k = 10) one-step reference on the same training trials.
    pub knn_step: f64,
    pub knn_position_mm_step: f64,
    pub knn_position_mm_step_ci: f64,
    pub knn_orientation_deg_step: f64,
    /// The nearest-action (1 and 5 neighbours) long-term references.
    pub nearest_action_long: f64,
    pub nearest_action_position_mm_long: f64,
    pub nearest_action_position_mm_long_ci: f64,
    pub nearest_action_orientation_deg_long: f64,
    pub nearest_actions5_long: f64,
    pub nearest_actions5_position_mm_long: f64,
    pub nearest_actions5_position_mm_long_ci: f64,
    pub nearest_actions5_orientation_deg_long: f64,
    pub misclass_fine: f64,
    pub misclass_fine_ci: f64,
    pub misclass_coarse: f64,
    pub misclass_coarse_ci: f64,
    pub misclass_fine_long: f64,
    pub misclass_coarse_long: f64,
    /// Trials whose behaviour `predict_concept` got wrong.
    pub misclass_behavior_trial: f64,
    /// The same from the behaviour most of the 1 and 5 nearest training actions showed.
    pub nearest_action_misclass_behavior: f64,
    pub nearest_actions5_misclass_behavior: f64,
    /// Long-term, trial by trial against the 5 nearest actions ([`crate::learning::stats::Tail`],
    /// pooled over the evaluations): the share of trials on which pushlearn is more than twice
    /// as far off, the share of its error they hold and the share of them whose behaviour it
    /// got wrong; the share of trials on which the reference is, and of its error they hold.
    #[serde(default)]
    pub long_tail_worse: f64,
    #[serde(default)]
    pub long_tail_worse_error: f64,
    #[serde(default)]
    pub long_tail_worse_wrong_behavior: f64,
    #[serde(default)]
    pub long_tail_better: f64,
    #[serde(default)]
    pub long_tail_better_error: f64,
    pub reanchor_rate_long: f64,
    /// One-step NRMSE of every decoding/anchoring variant (name → value).
    pub nrmse_step_variants: Vec<(String, f64)>,
    /// Long-term NRMSE of both decodings.
    pub nrmse_long_variants: Vec<(String, f64)>,
    /// Mean total states of the leaves' trajectory machines.
    pub states: f64,
    pub regions: f64,
    /// Mean training time to reach this size (s), evaluation excluded.
    pub seconds: f64,
}

/// Per-repeat traces for the plots.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PushTrace {
    pub mode: Option<LearningMode>,
    pub repeat: usize,
    /// (iteration, region, normErrorL) for every recorded reward.
    pub rewards: Vec<(usize, usize, f64)>,
    /// (iteration, start pose) of every chosen action.
    pub actions: Vec<(usize, usize)>,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct PushReport {
    pub results: Vec<PushResult>,
    /// The least share of the first validation set's trials any predictor of the behaviour
    /// from the action alone gets wrong ([`behavior_ceiling`], [`CEILING_DRAWS`] draws): the
    /// floor of every `misclass_behavior_trial`.
    pub oracle_misclass_behavior: f64,
    #[serde(skip)]
    pub traces: Vec<PushTrace>,
    /// A learner at the largest size of the first mode and repeat, for trajectory plots.
    #[serde(skip)]
    pub example: Option<Learner>,
    #[serde(skip)]
    pub validation_example: Vec<Trial>,
}

fn mix(seed: u64, a: u64, b: u64) -> u64 {
    let mut z =
        seed ^ a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ b.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Simulates `n` random pushes from `seed` (with tracker noise when asked).
pub fn random_trials(
    sim: &Simulator,
    n: usize,
    seed: u64,
    noise: Option<&TrackerNoise>,
) -> Vec<Trial> {
    random_pushes(sim, n, seed, noise)
        .into_iter()
        .map(|(_, t)| t)
        .collect()
}

/// [`random_trials`] with each trial's action.
pub fn random_pushes(
    sim: &Simulator,
    n: usize,
    seed: u64,
    noise: Option<&TrackerNoise>,
) -> Vec<(Action, Trial)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|k| {
            let action = sim.action_space().sample(&mut rng);
            let mut t = sim.run(&action, mix(seed, 7, k as u64));
            if let Some(noise) = noise {
                noise.apply(&mut t, &mut rng);
            }
            (action, t)
        })
        .collect()
}

/// Physics draws per action of [`behavior_ceiling`] in `experiment push`.
pub const CEILING_DRAWS: usize = 16;

/// How often the behaviour of a push differs from the one most of `draws` fresh simulations of
/// its action showed (new physics and start jitter each: everything the action leaves open).
/// That majority is what the best predictor from the action alone would answer, so no
/// `predict_concept` can be wrong less often, up to the draws' own sampling error: 0 on the
/// fixed scene, whatever the varied scene's physical variation makes of its boundaries. Each
/// push's behaviour is its simulator label (the truth, before any tracker noise).
pub fn behavior_ceiling(
    sim: &Simulator,
    pushes: &[(Action, Trial)],
    draws: usize,
    seed: u64,
    labels: &LabelThresholds,
) -> Misclassification {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let label = |t: &Trial| t.behavior.unwrap_or_else(|| features::behavior(t, labels));
    let majorities = map_pulled(
        pushes.iter().enumerate().collect(),
        threads,
        |(k, (a, _))| {
            let mut counts = [0usize; Behavior::ALL.len()];
            for d in 0..draws {
                counts[label(&sim.run(a, mix(seed, 9 + k as u64, d as u64))).index()] += 1;
            }
            // The first of the most frequent: ties go to the earlier behaviour.
            (0..counts.len())
                .rev()
                .max_by_key(|&b| counts[b])
                .unwrap_or(0)
        },
    );
    let mut m = Misclassification::default();
    for ((_, t), majority) in pushes.iter().zip(majorities) {
        m.add(majority, label(t).index());
    }
    m
}

struct Checkpoint {
    evals: Vec<Evaluation>,
    states: usize,
    regions: usize,
    seconds: f64,
}

impl PushExperiment {
    pub fn run(&self, mut progress: impl FnMut(&str)) -> PushReport {
        let sim = Simulator::new(self.object, self.physics.config());
        let noise = self.noise.then(TrackerNoise::default);
        let pushes: Vec<Vec<(Action, Trial)>> = (0..self.validation_sets)
            .map(|v| {
                random_pushes(
                    &sim,
                    self.validation_trials,
                    mix(self.seed, 1, v as u64),
                    noise.as_ref(),
                )
            })
            .collect();
        let ceiling = pushes.first().map(|p| {
            behavior_ceiling(&sim, p, CEILING_DRAWS, self.seed, &self.params.labels).rate()
        });
        let validation: Vec<Vec<Trial>> = pushes
            .into_iter()
            .map(|p| p.into_iter().map(|(_, t)| t).collect())
            .collect();
        let mut sizes = self.sizes.clone();
        sizes.sort_unstable();
        sizes.dedup();
        let max = sizes.last().copied().unwrap_or(0);
        // One scaling for every NRMSE of the run (all modes, repeats and sizes), fitted on the
        // first validation set: each learner's own scaling comes from its first trials, and
        // errors on different scalings do not compare.
        let fixed = FeatureScaling::fit(validation.first().map_or(&[][..], |v| v.as_slice()));
        let mut report = PushReport {
            oracle_misclass_behavior: ceiling.unwrap_or(f64::NAN),
            validation_example: validation.first().cloned().unwrap_or_default(),
            ..PushReport::default()
        };
        for &mode in &self.modes {
            let mut per_size: Vec<Vec<Checkpoint>> = (0..sizes.len()).map(|_| Vec::new()).collect();
            for repeat in 0..self.repeats {
                let run_seed = mix(self.seed, 2, repeat as u64);
                let mut params = self.params.clone();
                params.seed = run_seed;
                params.policy.epsilon = match mode {
                    LearningMode::Online => 1.0,
                    LearningMode::Active => self.epsilon,
                };
                let mut learner = Learner::new(params);
                learner.set_reference_motors(sim.action_space().reference_motors(4096));
                let mut rng = ChaCha8Rng::seed_from_u64(mix(run_seed, 3, 0));
                let mut trace = PushTrace {
                    mode: Some(mode),
                    repeat,
                    ..PushTrace::default()
                };
                let mut seconds = 0.0;
                let mut next_size = 0;
                let mut learnt: Vec<Trial> = Vec::with_capacity(max);
                // What the learnt pushes did, for choosing within a region (`within`).
                let mut outcomes = OutcomeMemory::new();
                let within = learner.params().policy.within;
                let neighbours = learner.params().policy.neighbours;
                for i in 0..max {
                    let started = Instant::now();
                    let space = sim.action_space();
                    let candidates: Vec<_> = (0..learner.params().policy.candidates.max(1))
                        .map(|_| space.sample(&mut rng))
                        .collect();
                    let motors: Vec<Pose> =
                        candidates.iter().map(|a| space.motor_command(a)).collect();
                    let regions = learner.route_all(&motors);
                    let score = |k: usize| outcomes.score(&candidates[k], neighbours);
                    let choice = policy::choose_scored(
                        &regions,
                        |r, share| learner.reward_in_share(r, Some(share)),
                        (within == Within::Uncertain).then_some(&score as &dyn Fn(usize) -> f64),
                        learner
                            .params()
                            .policy
                            .epsilon_after(learner.trials_learnt()),
                        &mut rng,
                    )
                    .expect("candidates are never empty");
                    let action = candidates[choice.candidate];
                    learner.log_action(action, &choice);
                    trace.actions.push((i, action.start_pose));
                    let mut trial = sim.run(&action, mix(run_seed, 4, i as u64));
                    if let Some(noise) = &noise {
                        noise.apply(&mut trial, &mut rng);
                    }
                    if let Err(e) = learner.learn(trial.clone()) {
                        progress(&format!("trial {i} refused: {e}"));
                        continue;
                    }
                    outcomes.add(&action, &trial);
                    learnt.push(trial);
                    if let Err(e) = learner.rebuild_stale() {
                        progress(&format!("machine rebuild failed after trial {i}: {e}"));
                    }
                    seconds += started.elapsed().as_secs_f64();
                    while next_size < sizes.len() && i + 1 == sizes[next_size] {
                        progress(&format!(
                            "{} repeat {}: {} trials learnt in {:.1} s, {} regions, {} states; evaluating",
                            mode.as_str(),
                            repeat + 1,
                            i + 1,
                            seconds,
                            learner.leaves().len(),
                            learner.machine_states()
                        ));
                        let references = References::fit(&learnt, &fixed);
                        let opts = EvalOptions {
                            scaling: Some(&fixed),
                            references: references.as_ref(),
                            variants: self.variants,
                        };
                        let evals = validation
                            .iter()
                            .filter_map(|set| evaluate_with(&learner, set, &opts).ok())
                            .collect();
                        per_size[next_size].push(Checkpoint {
                            evals,
                            states: learner.machine_states(),
                            regions: learner.leaves().len(),
                            seconds,
                        });
                        next_size += 1;
                    }
                }
                for (r, model) in learner.regions().iter().enumerate() {
                    for p in &model.rewards {
                        trace.rewards.push((p.iteration, r, p.norm_error_l));
                    }
                }
                report.traces.push(trace);
                if report.example.is_none() {
                    report.example = Some(learner);
                }
            }
            for (k, checkpoints) in per_size.iter().enumerate() {
                report.results.push(summarise(sizes[k], mode, checkpoints));
            }
        }
        report
    }
}

fn summarise(trials: usize, mode: LearningMode, cps: &[Checkpoint]) -> PushResult {
    let evals: Vec<&Evaluation> = cps.iter().flat_map(|c| c.evals.iter()).collect();
    let col = |f: &dyn Fn(&Evaluation) -> f64| -> Vec<f64> {
        evals
            .iter()
            .map(|e| f(e))
            .filter(|v| v.is_finite())
            .collect()
    };
    let mean = |f: &dyn Fn(&Evaluation) -> f64| mean_ci(&col(f)).mean;
    let step = mean_ci(&col(&|e| e.step.nrmse()));
    let long = mean_ci(&col(&|e| e.long.nrmse()));
    let step_mm = mean_ci(&col(&|e| e.step.position_mm()));
    let long_mm = mean_ci(&col(&|e| e.long.position_mm()));
    let step_deg = mean_ci(&col(&|e| e.step.orientation_deg()));
    let long_deg = mean_ci(&col(&|e| e.long.orientation_deg()));
    let knn_mm = mean_ci(&col(&|e| e.knn_step.position_mm()));
    let nearest_mm = mean_ci(&col(&|e| e.nearest_action_long.position_mm()));
    let nearest5_mm = mean_ci(&col(&|e| e.nearest_actions5_long.position_mm()));
    let fine = mean_ci(&col(&|e| e.fine_step.rate()));
    let coarse = mean_ci(&col(&|e| e.coarse_step.rate()));
    let n = cps.len().max(1) as f64;
    let tail = evals.iter().fold(Tail::default(), |mut t, e| {
        t.merge(&e.long_tail);
        t
    });
    PushResult {
        trials,
        mode,
        nrmse_step: step.mean,
        nrmse_step_ci: step.ci,
        nrmse_long: long.mean,
        nrmse_long_ci: long.ci,
        persistence_step: mean(&|e| e.persistence_step.nrmse()),
        persistence_long: mean(&|e| e.persistence_long.nrmse()),
        velocity_step: mean(&|e| e.velocity_step.nrmse()),
        position_mm_step: step_mm.mean,
        position_mm_step_ci: step_mm.ci,
        position_mm_long_ci: long_mm.ci,
        orientation_deg_step_ci: step_deg.ci,
        orientation_deg_long_ci: long_deg.ci,
        position_mm_step_without_next: mean(&|e| e.step_without_next.position_mm()),
        orientation_deg_step_without_next: mean(&|e| e.step_without_next.orientation_deg()),
        persistence_position_mm_long: mean(&|e| e.persistence_long.position_mm()),
        persistence_orientation_deg_long: mean(&|e| e.persistence_long.orientation_deg()),
        velocity_position_mm_step: mean(&|e| e.velocity_step.position_mm()),
        velocity_orientation_deg_step: mean(&|e| e.velocity_step.orientation_deg()),
        knn_step: mean(&|e| e.knn_step.nrmse()),
        knn_position_mm_step: knn_mm.mean,
        knn_position_mm_step_ci: knn_mm.ci,
        knn_orientation_deg_step: mean(&|e| e.knn_step.orientation_deg()),
        nearest_action_long: mean(&|e| e.nearest_action_long.nrmse()),
        nearest_action_position_mm_long: nearest_mm.mean,
        nearest_action_position_mm_long_ci: nearest_mm.ci,
        nearest_action_orientation_deg_long: mean(&|e| e.nearest_action_long.orientation_deg()),
        nearest_actions5_long: mean(&|e| e.nearest_actions5_long.nrmse()),
        nearest_actions5_position_mm_long: nearest5_mm.mean,
        nearest_actions5_position_mm_long_ci: nearest5_mm.ci,
        nearest_actions5_orientation_deg_long: mean(&|e| e.nearest_actions5_long.orientation_deg()),
        orientation_deg_step: step_deg.mean,
        position_mm_long: long_mm.mean,
        orientation_deg_long: long_deg.mean,
        persistence_position_mm_step: mean(&|e| e.persistence_step.position_mm()),
        persistence_orientation_deg_step: mean(&|e| e.persistence_step.orientation_deg()),
        misclass_fine: fine.mean,
        misclass_fine_ci: fine.ci,
        misclass_coarse: coarse.mean,
        misclass_coarse_ci: coarse.ci,
        misclass_fine_long: mean(&|e| e.fine_long.rate()),
        misclass_coarse_long: mean(&|e| e.coarse_long.rate()),
        misclass_behavior_trial: mean(&|e| e.behavior_trial.rate()),
        nearest_action_misclass_behavior: mean(&|e| e.nearest_action_behavior.rate()),
        nearest_actions5_misclass_behavior: mean(&|e| e.nearest_actions5_behavior.rate()),
        long_tail_worse: tail.worse_share(),
        long_tail_worse_error: tail.worse_error_share(),
        long_tail_worse_wrong_behavior: tail.worse_wrong_behavior_share(),
        long_tail_better: tail.better_share(),
        long_tail_better_error: tail.better_error_share(),
        reanchor_rate_long: mean(&|e| e.reanchored as f64 / e.long_steps.max(1) as f64),
        nrmse_step_variants: STEP_VARIANTS
            .iter()
            .enumerate()
            .map(|(k, &(d, a))| {
                let v = mean(&|e| e.step_variants.get(k).map_or(f64::NAN, |v| v.nrmse()));
                (variant_name(d, Some(a)), v)
            })
            .filter(|(_, v)| v.is_finite())
            .collect(),
        nrmse_long_variants: LONG_VARIANTS
            .iter()
            .enumerate()
            .map(|(k, &d)| {
                let v = mean(&|e| e.long_variants.get(k).map_or(f64::NAN, |v| v.nrmse()));
                (variant_name(d, None), v)
            })
            .filter(|(_, v)| v.is_finite())
            .collect(),
        states: cps.iter().map(|c| c.states as f64).sum::<f64>() / n,
        regions: cps.iter().map(|c| c.regions as f64).sum::<f64>() / n,
        seconds: cps.iter().map(|c| c.seconds).sum::<f64>() / n,
    }
}

/// The results as a plain-text table.
pub fn format_table(results: &[PushResult]) -> String {
    let mut s = String::new();
    s.push_str(
        "trials  mode    NRMSE step (±CI)      persist  const-vel  NRMSE long (±CI)      persist   pos mm  ori deg  fine   coarse  fine-L coarse-L  states  regions  seconds\n",
    );
    for r in results {
        s.push_str(&format!(
            "{:>6}  {:<6}  {:.5} ± {:.5}     {:.5}  {:.5}    {:.5} ± {:.5}     {:.5}   {:>6.2}  {:>7.2}  {:.3}  {:.3}   {:.3}  {:.3}    {:>6.0}  {:>7.1}  {:>7.1}\n",
            r.trials,
            r.mode.as_str(),
            r.nrmse_step,
            r.nrmse_step_ci,
            r.persistence_step,
            r.velocity_step,
            r.nrmse_long,
            r.nrmse_long_ci,
            r.persistence_long,
            r.position_mm_step,
            r.orientation_deg_step,
            r.misclass_fine,
            r.misclass_coarse,
            r.misclass_fine_long,
            r.misclass_coarse_long,
            r.states,
            r.regions,
            r.seconds
        ));
    }
    s.push_str(
        "\nphysical units, beside the references on the same trials (mm / degrees per predicted step; NRMSE on the run's one fixed scaling):\n",
    );
    s.push_str(
        "trials  mode    one-step mm (±CI)   deg (±CI)        no a(t+1) mm/deg  persist mm/deg  const-vel mm/deg  k-NN(10) mm/deg   | long mm (±CI)      deg (±CI)      persist mm/deg   1-NN-actions mm/deg  5-NN-actions mm/deg | NRMSE step/k-NN  long/1-NN   behaviour wrong (trials; 1-NN/5-NN-actions)\n",
    );
    for r in results {
        s.push_str(&format!(
            "{:>6}  {:<6}  {:>7.4} ± {:.4}  {:>5.3} ± {:.3}    {:>7.4}/{:<6.3}   {:>6.3}/{:<6.3}  {:>6.3}/{:<6.3}     {:>6.4}/{:<6.3}   | {:>6.3} ± {:.3}    {:>5.2} ± {:.2}    {:>6.2}/{:<6.2}   {:>6.3}/{:<6.3}        {:>6.3}/{:<6.3}      | {:.4}/{:.4}    {:.4}/{:.4}   {:.4} ({:.4}/{:.4})\n",
            r.trials,
            r.mode.as_str(),
            r.position_mm_step,
            r.position_mm_step_ci,
            r.orientation_deg_step,
            r.orientation_deg_step_ci,
            r.position_mm_step_without_next,
            r.orientation_deg_step_without_next,
            r.persistence_position_mm_step,
            r.persistence_orientation_deg_step,
            r.velocity_position_mm_step,
            r.velocity_orientation_deg_step,
            r.knn_position_mm_step,
            r.knn_orientation_deg_step,
            r.position_mm_long,
            r.position_mm_long_ci,
            r.orientation_deg_long,
            r.orientation_deg_long_ci,
            r.persistence_position_mm_long,
            r.persistence_orientation_deg_long,
            r.nearest_action_position_mm_long,
            r.nearest_action_orientation_deg_long,
            r.nearest_actions5_position_mm_long,
            r.nearest_actions5_orientation_deg_long,
            r.nrmse_step,
            r.knn_step,
            r.nrmse_long,
            r.nearest_action_long,
            r.misclass_behavior_trial,
            r.nearest_action_misclass_behavior,
            r.nearest_actions5_misclass_behavior,
        ));
    }
    if results.iter().any(|r| r.long_tail_worse.is_finite()) {
        s.push_str(&format!(
            "\nlong-term, trial by trial against the 5 nearest actions (more than {}x as far off, and by over {} mm):\n\
             trials  mode    pushlearn worse: trials  its error  behaviour wrong | 5-NN-actions worse: trials  its error\n",
            Tail::FACTOR,
            1000.0 * Tail::FLOOR,
        ));
        for r in results {
            s.push_str(&format!(
                "{:>6}  {:<6}  {:>22.1}%  {:>8.1}%  {:>14.1}% | {:>27.1}%  {:>8.1}%\n",
                r.trials,
                r.mode.as_str(),
                100.0 * r.long_tail_worse,
                100.0 * r.long_tail_worse_error,
                100.0 * r.long_tail_worse_wrong_behavior,
                100.0 * r.long_tail_better,
                100.0 * r.long_tail_better_error,
            ));
        }
    }
    if results.iter().all(|r| r.nrmse_step_variants.is_empty()) {
        return s;
    }
    s.push_str("\nvariants (NRMSE):\n");
    for r in results {
        let parts: Vec<String> = r
            .nrmse_step_variants
            .iter()
            .map(|(n, v)| format!("step {n} {v:.5}"))
            .chain(
                r.nrmse_long_variants
                    .iter()
                    .map(|(n, v)| format!("long {n} {v:.5}")),
            )
            .collect();
        s.push_str(&format!(
            "{:>6}  {:<6}  {}\n",
            r.trials,
            r.mode.as_str(),
            parts.join(", ")
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ceiling(physics: Physics, seed: u64) -> Misclassification {
        let sim = Simulator::new(ObjectKind::Polyflap, physics.config());
        let pushes = random_pushes(&sim, 40, seed, None);
        behavior_ceiling(&sim, &pushes, 8, seed, &LabelThresholds::default())
    }

    #[test]
    fn the_behaviour_ceiling_is_exact_on_the_fixed_scene_and_not_on_the_varied_one() {
        // The fixed scene's physics is the same at every push: every draw repeats the push.
        let fixed = ceiling(Physics::Fixed, 3);
        assert_eq!((fixed.wrong, fixed.total), (0, 40));
        // On the varied scene pushes near a boundary between behaviours go either way, so some
        // push does what most of its action's draws did not; most pushes are not near one.
        let varied = ceiling(Physics::Varied, 3);
        assert_eq!(varied.total, 40);
        assert!(
            varied.wrong > 0 && varied.rate() < 0.4,
            "{} of 40",
            varied.wrong
        );
    }
}
