//! The noisy automaton of thesis §6.1 (Tables 5–6, Figs. 28–31): a second-order Markov source
//! over three Gaussian clusters a = [0, 0], b = [1, 0], c = [0, 1] with common deviation σ.
//!
//! Our reading of Fig. 28 (not printed in the text), reconstructed from Tables 5–6: after b and
//! after c the next symbol is always a (P(a|·b) = P(a|·c) = 1, which is why P(a|ba) and
//! P(a|ca) are 0 in every column); after "ba" the next is b with probability x and c with 1 − x;
//! after "ca" the next is b with 1 − x and c with x. Every sequence starts with a (the thesis:
//! "the starting input symbol for all experiments was always a") followed by b: Table 5's
//! x = 1 column has P(b|ba) = 1 and P(b|ca) = P(c|ca) = 0, i.e. "ba" occurs and "ca" never
//! does, which is what "a b a b …" gives (a random first successor would lock half of the
//! sequences into "a c a c …"). Checked against Table 5's rows: P(a|ba) = P(a|ca) = 0 in every
//! column, P(b|ba) + P(c|ba) = 1, P(b|ca) + P(c|ca) = 1 wherever "ca" occurs.
//!
//! The machine's data (§6.1): input and state vector at step t are the point i(t); the output
//! is the difference vector o(t) = i(t+1) − i(t) (the thesis writes i(t) − i(t−1) with its
//! shifted output index, footnote to Eq. 36: the output of step t is the transition that
//! leaves i(t)), quantized into the four transitions ab, ac, ba, ca.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// The cluster means a, b, c.
pub const MEANS: [[f64; 2]; 3] = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
/// Symbol names, in `MEANS` order.
pub const NAMES: [&str; 3] = ["a", "b", "c"];

/// A generated sequence: points (row-major, 2-D) and their true symbols (0 = a, 1 = b, 2 = c).
#[derive(Clone, Debug, PartialEq)]
pub struct AutomatonData {
    pub points: Vec<f64>,
    pub symbols: Vec<usize>,
}

/// The next symbol after `prev2, prev1` (see the module doc).
fn next_symbol(prev2: Option<usize>, prev1: usize, x: f64, rng: &mut ChaCha8Rng) -> usize {
    let repeat = rng.random::<f64>() < x;
    match (prev2, prev1, repeat) {
        (_, 1, _) | (_, 2, _) => 0,
        (Some(1), 0, true) | (Some(2), 0, false) => 1,
        (Some(2), 0, true) | (Some(1), 0, false) => 2,
        _ => 1,
    }
}

/// An automaton of the §6.1 family: the thesis's transition structure (see the module doc)
/// over three Gaussian clusters placed anywhere, at any scale, with any x and σ. The thesis's
/// own is [`Automaton::thesis`]; [`Automaton::random`] draws others, to check that defaults
/// work whatever the data's units.
#[derive(Clone, Debug, PartialEq)]
pub struct Automaton {
    /// The cluster means a, b, c.
    pub means: [[f64; 2]; 3],
    /// Common standard deviation of the clusters.
    pub sigma: f64,
    /// P(b | ba) = P(c | ca).
    pub x: f64,
}

impl Automaton {
    /// The thesis's automaton: a = [0, 0], b = [1, 0], c = [0, 1].
    pub fn thesis(sigma: f64, x: f64) -> Automaton {
        Automaton {
            means: MEANS,
            sigma,
            x,
        }
    }

    /// A random member of the family, seeded: a length scale L = 10^u with u uniform in
    /// [−3, 3], an offset of up to 100·L, three centres uniform in a square of side 2L (redrawn
    /// until the closest two are ≥ 0.5·L apart), σ of 3–8% of the closest pair's distance (the
    /// clusters stay apart: the test is of the defaults, not of overlapping clusters, §6.1's
    /// σ = 0.3), and x in [0.1, 0.4] ∪ [0.6, 0.9] (x = 0.5 makes the two a-states one).
    pub fn random(seed: u64) -> Automaton {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_a070);
        let scale = 10f64.powf(rng.random_range(-3.0..3.0));
        let offset = [
            rng.random_range(-100.0..100.0) * scale,
            rng.random_range(-100.0..100.0) * scale,
        ];
        let mut a = Automaton {
            means: MEANS,
            sigma: 0.0,
            x: 0.0,
        };
        loop {
            for m in a.means.iter_mut() {
                *m = [
                    offset[0] + rng.random_range(-1.0..1.0) * scale,
                    offset[1] + rng.random_range(-1.0..1.0) * scale,
                ];
            }
            if a.min_distance() >= 0.5 * scale {
                break;
            }
        }
        a.sigma = rng.random_range(0.03..0.08) * a.min_distance();
        let x: f64 = rng.random_range(0.1..0.4);
        a.x = if rng.random::<bool>() { x } else { 1.0 - x };
        a
    }

    /// Distance between the closest two centres.
    pub fn min_distance(&self) -> f64 {
        let d = |i: usize, j: usize| {
            let (p, q) = (self.means[i], self.means[j]);
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
        };
        d(0, 1).min(d(0, 2)).min(d(1, 2))
    }

    /// The four transitions ab, ac, ba, ca as difference vectors (the outputs' true values).
    pub fn transitions(&self) -> [[f64; 2]; 4] {
        let [a, b, c] = self.means;
        let diff = |p: [f64; 2], q: [f64; 2]| [q[0] - p[0], q[1] - p[1]];
        [diff(a, b), diff(a, c), diff(b, a), diff(c, a)]
    }

    /// States of the minimal Mealy machine over (input cluster, output transition): the state
    /// vector at an a-point must tell "after b" from "after c" unless x = 0.5 (or x = 1, where
    /// "ca" never occurs); the b- and c-points can share either a-state, their inputs differ.
    pub fn mealy_states(&self) -> usize {
        if (self.x - 0.5).abs() < 1e-12 || self.x >= 1.0 {
            1
        } else {
            2
        }
    }

    /// `n` points of the automaton.
    pub fn generate(&self, n: usize, seed: u64) -> AutomatonData {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sigma = self.sigma;
        let noise = Normal::new(0.0, sigma.max(0.0)).ok();
        let mut symbols = Vec::with_capacity(n);
        let mut points = Vec::with_capacity(2 * n);
        for t in 0..n {
            let s = if t == 0 {
                0
            } else {
                next_symbol(
                    t.checked_sub(2).map(|i| symbols[i]),
                    symbols[t - 1],
                    self.x,
                    &mut rng,
                )
            };
            symbols.push(s);
            for m in self.means[s] {
                let e = match (&noise, sigma > 0.0) {
                    (Some(nz), true) => nz.sample(&mut rng),
                    _ => 0.0,
                };
                points.push(m + e);
            }
        }
        AutomatonData { points, symbols }
    }
}

/// `n` points of the thesis's automaton with parameter `x` and noise `sigma`.
pub fn generate(n: usize, sigma: f64, x: f64, seed: u64) -> AutomatonData {
    Automaton::thesis(sigma, x).generate(n, seed)
}

/// The data as a `pushlearn extract` sequences file (one line): input and state are the point
/// i(t), output the difference i(t+1) − i(t); the last step's output is a placeholder (a
/// sequence of m steps gives m − 1 events).
pub fn sequences_jsonl(data: &AutomatonData) -> String {
    let p = &data.points;
    let n = p.len() / 2;
    let steps: Vec<serde_json::Value> = (0..n)
        .map(|t| {
            let i = [p[2 * t], p[2 * t + 1]];
            let o = if t + 1 < n {
                [p[2 * t + 2] - i[0], p[2 * t + 3] - i[1]]
            } else {
                [0.0, 0.0]
            };
            serde_json::json!({"input": i, "state": i, "output": o})
        })
        .collect();
    format!("{}\n", serde_json::json!({ "steps": steps }))
}

use std::fmt::Write as _;
use std::path::PathBuf;

use crate::ssm::quantizer::{GngPreset, QuantizerError, fit_robust_gng};
use crate::ssm::{
    ExtractParams, Machine, NearestPrototype, Sequence, SymbolQuantizer, extract, parse_sequence,
};

/// The four transitions of the source as difference vectors: ab, ac, ba, ca.
pub const TRANSITIONS: [[f64; 2]; 4] = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]];
/// Names of [`TRANSITIONS`].
pub const TRANSITION_NAMES: [&str; 4] = ["ab", "ac", "ba", "ca"];

/// How the experiment quantizes inputs and outputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum QuantizerChoice {
    /// RobustGNG fitted on the training points and differences (the thesis).
    Gng,
    /// Nearest of the known means and transition vectors: isolates CrySSMEx from the
    /// quantizer's errors.
    Oracle,
    /// RobustGNG with the data-adapted parameters that `pushlearn extract` uses by default
    /// (`quantize::Params::auto`).
    Auto,
}

#[derive(clap::Args, Debug, Clone)]
pub struct AutomatonArgs {
    /// Training set sizes (points).
    #[arg(long, value_delimiter = ',', default_value = "1000,10000")]
    pub points: Vec<usize>,
    /// Noise deviations σ.
    #[arg(long, value_delimiter = ',', default_value = "0,0.1,0.2,0.3")]
    pub sigmas: Vec<f64>,
    /// Transition parameters x.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0,0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1"
    )]
    pub xs: Vec<f64>,
    /// Points of the test sequence the parser runs on.
    #[arg(long, default_value_t = 10_000)]
    pub test_points: usize,
    #[arg(long, value_enum, default_value_t = QuantizerChoice::Gng)]
    pub quantizer: QuantizerChoice,
    /// Extract Moore machines (the thesis's Tables 5–6) instead of Mealy machines.
    #[arg(long)]
    pub moore: bool,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Directory for the DOT file of σ = 0, x = 0.1 (and the sequences of `--random`).
    #[arg(long, default_value = "automaton-out")]
    pub out_dir: PathBuf,
    /// Instead of the thesis's tables: this many random automata of the family (other
    /// centres, scales from 10⁻³ to 10³, other x and σ; `Automaton::random`), each with the
    /// first of `--points`, quantized with `--quantizer` (use `auto` for `pushlearn extract`'s
    /// defaults). Each training sequence is also written to `--out-dir` as
    /// `random_<i>.jsonl`, a `pushlearn extract` input.
    #[arg(long)]
    pub random: Option<usize>,
    /// CrySSMEx parameters as JSON (any subset of the fields of `ExtractParams`).
    #[arg(long, value_name = "FILE.json")]
    pub extract_params: Option<PathBuf>,
}

/// Errors of the experiment.
#[derive(Debug, thiserror::Error)]
pub enum AutomatonError {
    #[error(transparent)]
    Ssm(#[from] crate::ssm::Error),
    #[error(transparent)]
    Quantizer(#[from] QuantizerError),
    #[error("{0}")]
    Io(String),
    #[error("invalid argument: {0}")]
    BadArgs(String),
}

fn check_args(args: &AutomatonArgs) -> Result<(), AutomatonError> {
    let bad = |m: String| Err(AutomatonError::BadArgs(m));
    if let Some(p) = args.points.iter().find(|&&p| p < 3) {
        return bad(format!("--points {p}: at least 3 points are needed"));
    }
    if args.test_points < 3 {
        return bad(format!("--test-points {}: at least 3", args.test_points));
    }
    if let Some(s) = args.sigmas.iter().find(|s| !s.is_finite() || **s < 0.0) {
        return bad(format!("--sigmas {s}: must be finite and ≥ 0"));
    }
    if let Some(x) = args.xs.iter().find(|x| !(0.0..=1.0).contains(*x)) {
        return bad(format!("--xs {x}: must be in [0, 1]"));
    }
    Ok(())
}

/// One (points, σ, x) run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunResult {
    pub points: usize,
    pub sigma: f64,
    pub x: f64,
    pub states: usize,
    pub input_symbols: usize,
    pub output_symbols: usize,
    pub iterations: usize,
    /// [P(a|ba), P(b|ba), P(c|ba), P(a|ca), P(b|ca), P(c|ca)], `None` when the context never
    /// occurs in the test sequence.
    pub probs: [Option<f64>; 6],
    /// Mean −log2 p(observed output) over the test sequence, plain and filtered parsing.
    pub logloss_plain: f64,
    pub logloss_filter: f64,
    /// Fraction of test steps that were re-anchored.
    pub reanchor_rate: f64,
    pub seconds: f64,
    pub machine: Machine,
    pub input_names: Vec<String>,
    pub output_names: Vec<String>,
}

impl RunResult {
    /// Largest |reconstructed − generating| over P(b|ba), P(c|ba), P(b|ca), P(c|ca).
    pub fn max_error(&self) -> f64 {
        let want = [
            None,
            Some(self.x),
            Some(1.0 - self.x),
            None,
            Some(1.0 - self.x),
            Some(self.x),
        ];
        self.probs
            .iter()
            .zip(want)
            .filter_map(|(p, w)| Some((p.as_ref()? - w?).abs()))
            .fold(0.0, f64::max)
    }
}

fn differences(points: &[f64]) -> Vec<f64> {
    points
        .chunks_exact(2)
        .zip(points.chunks_exact(2).skip(1))
        .flat_map(|(a, b)| [b[0] - a[0], b[1] - a[1]])
        .collect()
}

/// Names each quantizer symbol by its nearest reference vector.
fn names_by_reference(q: &NearestPrototype, refs: &[[f64; 2]], names: &[&str]) -> Vec<String> {
    (0..q.len())
        .map(|i| {
            let p = q.prototype(i);
            let (k, _) = refs
                .iter()
                .enumerate()
                .map(|(k, r)| (k, (p[0] - r[0]).powi(2) + (p[1] - r[1]).powi(2)))
                .fold((0, f64::INFINITY), |b, c| if c.1 < b.1 { c } else { b });
            names[k].to_string()
        })
        .collect()
}

/// Runs one (points, σ, x) configuration of the thesis's automaton.
pub fn run_one(
    points: usize,
    sigma: f64,
    x: f64,
    args: &AutomatonArgs,
) -> Result<RunResult, AutomatonError> {
    check_args(args)?;
    let seed = args
        .seed
        .wrapping_mul(1_000_003)
        .wrapping_add(points as u64 * 7919 + (sigma * 1000.0) as u64 * 31 + (x * 1000.0) as u64);
    let params = ExtractParams {
        moore: args.moore,
        ..extract_params(args)?
    };
    run_automaton(
        &Automaton::thesis(sigma, x),
        points,
        args.test_points,
        args.quantizer,
        &params,
        seed,
    )
}

/// The `--extract-params` file laid over the defaults.
pub fn extract_params(args: &AutomatonArgs) -> Result<ExtractParams, AutomatonError> {
    match &args.extract_params {
        None => Ok(ExtractParams::default()),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| AutomatonError::Io(format!("{}: {e}", path.display())))?;
            serde_json::from_str(&text)
                .map_err(|e| AutomatonError::BadArgs(format!("{}: {e}", path.display())))
        }
    }
}

/// Trains on `points` points of `spec` and reads the transition probabilities off the
/// parser's predictions on a fresh test sequence of `test_points` points.
pub fn run_automaton(
    spec: &Automaton,
    points: usize,
    test_points: usize,
    quantizer: QuantizerChoice,
    params: &ExtractParams,
    seed: u64,
) -> Result<RunResult, AutomatonError> {
    if points < 3 || test_points < 3 {
        return Err(AutomatonError::BadArgs(
            "at least 3 training and 3 test points are needed".into(),
        ));
    }
    let t0 = std::time::Instant::now();
    let (sigma, x) = (spec.sigma, spec.x);
    let train = spec.generate(points, seed);
    let test = spec.generate(test_points, seed ^ 0x9e37_79b9_7f4a_7c15);
    let diffs = differences(&train.points);
    let trans = spec.transitions();
    let flat_means: Vec<f64> = spec.means.iter().flatten().copied().collect();
    let flat_trans: Vec<f64> = trans.iter().flatten().copied().collect();
    let (qi, qo) = match quantizer {
        QuantizerChoice::Oracle => (
            NearestPrototype::new(2, flat_means).ok_or_else(|| QuantizerError("means".into()))?,
            NearestPrototype::new(2, flat_trans)
                .ok_or_else(|| QuantizerError("transitions".into()))?,
        ),
        QuantizerChoice::Gng => (
            fit_robust_gng(&train.points, 2, GngPreset::Synthetic, None, None, seed)?,
            fit_robust_gng(&diffs, 2, GngPreset::Synthetic, None, None, seed + 1)?,
        ),
        QuantizerChoice::Auto => (
            fit_robust_gng(&train.points, 2, GngPreset::Auto, None, None, seed)?,
            fit_robust_gng(&diffs, 2, GngPreset::Auto, None, None, seed + 1)?,
        ),
    };
    let input_names = names_by_reference(&qi, &spec.means, &NAMES);
    let output_names = names_by_reference(&qo, &trans, &TRANSITION_NAMES);
    let seq = Sequence {
        states: train.points.clone(),
        inputs: train.points[..2 * (points - 1)]
            .chunks_exact(2)
            .map(|p| qi.quantize(p))
            .collect(),
        outputs: diffs.chunks_exact(2).map(|d| qo.quantize(d)).collect(),
    };
    let ex = extract(&[seq], 2, qi.len(), qo.len(), params)?;
    let m = &ex.machine;
    // Parse the test sequence: every step's predicted output distribution.
    let n = test_points - 1;
    let t_inputs: Vec<usize> = test.points[..2 * n]
        .chunks_exact(2)
        .map(|p| qi.quantize(p))
        .collect();
    let t_outputs: Vec<usize> = differences(&test.points)
        .chunks_exact(2)
        .map(|d| qo.quantize(d))
        .collect();
    let plain = parse_sequence(m, &test.points, &t_inputs, Some(&t_outputs), false);
    let filt = parse_sequence(m, &test.points, &t_inputs, Some(&t_outputs), true);
    let logloss = |steps: &[crate::ssm::ParsedStep]| {
        let floor: f64 = 1e-6;
        steps
            .iter()
            .zip(&t_outputs)
            .map(|(s, &y)| {
                let p = s.outputs.iter().find(|o| o.0 == y).map_or(0.0, |o| o.1);
                -p.max(floor).log2()
            })
            .sum::<f64>()
            / steps.len().max(1) as f64
    };
    // P(next | prev cur) from the predictions at every true "ba" / "ca" context.
    let mut sums = [0.0; 6];
    let mut counts = [0usize; 2];
    for (t, step) in plain.iter().enumerate().take(n).skip(1) {
        let (p, c) = (test.symbols[t - 1], test.symbols[t]);
        if c != 0 || p == 0 {
            continue;
        }
        let k = if p == 1 { 0 } else { 1 };
        counts[k] += 1;
        for &(y, pr) in &step.outputs {
            let slot = match output_names[y].as_str() {
                "ab" => 1,
                "ac" => 2,
                _ => 0,
            };
            sums[3 * k + slot] += pr;
        }
    }
    let mut probs = [None; 6];
    for (i, p) in probs.iter_mut().enumerate() {
        let c = counts[i / 3];
        if c > 0 {
            *p = Some(sums[i] / c as f64);
        }
    }
    let reanchors = plain.iter().filter(|s| s.reanchored).count();
    Ok(RunResult {
        points,
        sigma,
        x,
        states: m.n_states(),
        input_symbols: qi.len(),
        output_symbols: qo.len(),
        iterations: ex.iterations,
        probs,
        logloss_plain: logloss(&plain),
        logloss_filter: logloss(&filt),
        reanchor_rate: reanchors as f64 / n.max(1) as f64,
        seconds: t0.elapsed().as_secs_f64(),
        machine: ex.machine,
        input_names,
        output_names,
    })
}

/// The table of one (points, σ), thesis layout (Tables 5–6) plus our diagnostics.
pub fn format_table(rows: &[RunResult], tolerance: Option<f64>) -> String {
    let mut s = String::new();
    let cell = |p: Option<f64>| p.map_or("  n.a.".to_string(), |v| format!("{v:6.2}"));
    let _ = write!(s, "{:<9}", "x");
    for r in rows {
        let _ = write!(s, "{:>6.1}", r.x);
    }
    s.push('\n');
    let labels = [
        "P(a|ba)", "P(b|ba)", "P(c|ba)", "P(a|ca)", "P(b|ca)", "P(c|ca)",
    ];
    for (i, l) in labels.iter().enumerate() {
        let _ = write!(s, "{l:<9}");
        for r in rows {
            s.push_str(&cell(r.probs[i]));
        }
        s.push('\n');
    }
    let mut line = |name: &str, f: &dyn Fn(&RunResult) -> String| {
        let _ = write!(s, "{name:<9}");
        for r in rows {
            let _ = write!(s, "{:>6}", f(r));
        }
        s.push('\n');
    };
    line("|err|max", &|r| format!("{:.3}", r.max_error()));
    line("states", &|r| r.states.to_string());
    line("symb i/o", &|r| {
        format!("{}/{}", r.input_symbols, r.output_symbols)
    });
    // `+ 0.0` turns a −0 into 0; the floor of impossible outputs can exceed the column.
    line("bits pl.", &|r| format!(" {:.3}", r.logloss_plain + 0.0));
    line("bits flt", &|r| format!(" {:.3}", r.logloss_filter + 0.0));
    line("reanch.", &|r| format!("{:.3}", r.reanchor_rate));
    if let Some(tol) = tolerance {
        let worst = rows.iter().map(RunResult::max_error).fold(0.0, f64::max);
        let _ = writeln!(
            s,
            "worst |error| {worst:.3}, target ±{tol}: {}",
            if worst <= tol + 1e-12 {
                "met"
            } else {
                "NOT met"
            }
        );
    }
    s
}

/// One row of `--random`: the automaton and what was extracted from it.
pub struct RandomRow {
    pub index: usize,
    pub automaton: Automaton,
    pub result: RunResult,
}

impl RandomRow {
    /// The right machine: the minimal state count and every probability within `tolerance`.
    pub fn recovered(&self, tolerance: f64) -> bool {
        self.result.states == self.automaton.mealy_states()
            && self.result.probs.iter().all(Option::is_some)
            && self.result.max_error() <= tolerance
    }
}

/// The seed of random automaton `i` under the master seed.
pub fn random_seed(master: u64, i: usize) -> u64 {
    master.wrapping_mul(0x9e37_79b9).wrapping_add(i as u64)
}

/// Extracts machines from `n` random automata ([`Automaton::random`]).
pub fn random_rows(n: usize, args: &AutomatonArgs) -> Result<Vec<RandomRow>, AutomatonError> {
    check_args(args)?;
    let points = args.points[0];
    let params = ExtractParams {
        moore: args.moore,
        ..extract_params(args)?
    };
    (0..n)
        .map(|i| {
            let seed = random_seed(args.seed, i);
            let automaton = Automaton::random(seed);
            let result = run_automaton(
                &automaton,
                points,
                args.test_points,
                args.quantizer,
                &params,
                seed,
            )?;
            Ok(RandomRow {
                index: i,
                automaton,
                result,
            })
        })
        .collect()
}

fn run_random(n: usize, args: &AutomatonArgs) -> Result<(), AutomatonError> {
    if args.moore {
        return Err(AutomatonError::BadArgs(
            "--random checks the minimal Mealy machine; drop --moore".into(),
        ));
    }
    let rows = random_rows(n, args)?;
    println!(
        "{n} random automata of the §6.1 family, {} points each, {} quantizer, Mealy",
        args.points[0],
        match args.quantizer {
            QuantizerChoice::Gng => "RobustGNG (synthetic preset)",
            QuantizerChoice::Oracle => "oracle",
            QuantizerChoice::Auto => "RobustGNG (extract's data-adapted defaults)",
        }
    );
    println!(
        "{:>3} {:>10} {:>6} {:>8} {:>7} {:>8} {:>9} {:>7}",
        "#", "min dist", "x", "σ/dist", "states", "symb i/o", "|err|max", "seconds"
    );
    for r in &rows {
        let a = &r.automaton;
        let res = &r.result;
        println!(
            "{:>3} {:>10.3e} {:>6.3} {:>8.3} {:>4}/{:<2} {:>8} {:>9.3} {:>7.2}",
            r.index,
            a.min_distance(),
            a.x,
            a.sigma / a.min_distance(),
            res.states,
            a.mealy_states(),
            format!("{}/{}", res.input_symbols, res.output_symbols),
            res.max_error(),
            res.seconds
        );
        let train = a.generate(args.points[0], random_seed(args.seed, r.index));
        let path = args.out_dir.join(format!("random_{}.jsonl", r.index));
        std::fs::write(&path, sequences_jsonl(&train))
            .map_err(|e| AutomatonError::Io(format!("{}: {e}", path.display())))?;
    }
    let ok = rows.iter().filter(|r| r.recovered(0.05)).count();
    println!("right machine (minimal states, every probability within 0.05): {ok}/{n}");
    Ok(())
}

/// `pushlearn experiment automaton`.
pub fn run(args: &AutomatonArgs) -> Result<(), AutomatonError> {
    check_args(args)?;
    std::fs::create_dir_all(&args.out_dir)
        .map_err(|e| AutomatonError::Io(format!("{}: {e}", args.out_dir.display())))?;
    if let Some(n) = args.random {
        return run_random(n, args);
    }
    println!(
        "noisy automaton (thesis §6.1), {} machines, {} quantizer, test sequence of {} points",
        if args.moore { "Moore" } else { "Mealy" },
        match args.quantizer {
            QuantizerChoice::Gng => "RobustGNG",
            QuantizerChoice::Oracle => "oracle",
            QuantizerChoice::Auto => "RobustGNG (data-adapted)",
        },
        args.test_points
    );
    println!("probabilities reconstructed from the parser's predicted output distributions");
    for &points in &args.points {
        for &sigma in &args.sigmas {
            let mut rows = Vec::new();
            for &x in &args.xs {
                let r = run_one(points, sigma, x, args)?;
                if sigma == 0.0 && (x - 0.1).abs() < 1e-9 {
                    let path = args
                        .out_dir
                        .join(format!("automaton_sigma0_x0.1_n{points}.dot"));
                    let dot = r
                        .machine
                        .to_dot(Some(&r.input_names), Some(&r.output_names), 0.0);
                    std::fs::write(&path, dot)
                        .map_err(|e| AutomatonError::Io(format!("{}: {e}", path.display())))?;
                }
                rows.push(r);
            }
            let tolerance = match (points, sigma <= 0.1 + 1e-12) {
                (p, true) if p >= 10_000 => Some(0.05),
                (p, true) if p >= 1_000 => Some(0.08),
                _ => None,
            };
            let secs: f64 = rows.iter().map(|r| r.seconds).sum();
            println!("\n== {points} points, σ = {sigma} ({secs:.1} s) ==");
            print!("{}", format_table(&rows, tolerance));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(points: usize, quantizer: QuantizerChoice) -> AutomatonArgs {
        AutomatonArgs {
            points: vec![points],
            sigmas: vec![0.0],
            xs: vec![0.5],
            test_points: 2000,
            quantizer,
            moore: false,
            seed: 1,
            out_dir: PathBuf::from("unused"),
            random: None,
            extract_params: None,
        }
    }

    #[test]
    fn random_automata_differ_in_scale_and_keep_their_clusters_apart() {
        let a: Vec<Automaton> = (0..20)
            .map(|i| Automaton::random(random_seed(1, i)))
            .collect();
        let scales: Vec<f64> = a.iter().map(Automaton::min_distance).collect();
        let (lo, hi) = scales
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(l, h), &s| (l.min(s), h.max(s)));
        assert!(hi / lo > 1e3, "scales {lo:e}..{hi:e}");
        for r in &a {
            assert!(r.sigma <= 0.08 * r.min_distance() && r.sigma > 0.0);
            assert!((0.1..=0.9).contains(&r.x) && (r.x - 0.5).abs() >= 0.1);
            assert_eq!(r.mealy_states(), 2);
        }
        // The thesis's automaton is the family's member with its centres.
        let t = Automaton::thesis(0.1, 0.3);
        assert_eq!(t.generate(50, 4), generate(50, 0.1, 0.3, 4));
        assert_eq!(t.transitions(), TRANSITIONS);
        // The sequences file gives m − 1 outputs that are the differences.
        let d = t.generate(5, 1);
        let line = sequences_jsonl(&d);
        let v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
        let o = v["steps"][1]["output"].as_array().unwrap();
        assert!((o[0].as_f64().unwrap() - (d.points[4] - d.points[2])).abs() < 1e-12);
    }

    /// The default quantizers of `pushlearn extract` (data-adapted κ and ε) and the default
    /// CrySSMEx recover the minimal machine of automata at scales from 10⁻³ to 10³: two
    /// states, and P(b|ba), P(c|ba), P(b|ca), P(c|ca) within 0.06 of the generating x (the
    /// sampling error of ~500 "ba" contexts is ~0.02). The thesis's robot presets failed here
    /// (one state and hundreds of output symbols at unit scale, one input symbol at 10⁻³).
    #[test]
    fn default_extraction_recovers_random_automata_at_any_scale() {
        let a = args(2000, QuantizerChoice::Auto);
        let rows = random_rows(4, &a).unwrap();
        for r in &rows {
            let res = &r.result;
            assert_eq!(
                (res.input_symbols, res.output_symbols),
                (3, 4),
                "automaton {}: {:?}",
                r.index,
                r.automaton
            );
            assert!(
                r.recovered(0.06),
                "automaton {} ({:?}): {} states, probabilities {:?}",
                r.index,
                r.automaton,
                res.states,
                res.probs
            );
        }
    }
}
