//! `pushlearn extract`: CrySSMEx on a sequences file (see `io::sequences`), writing the machine
//! with its input and output alphabets/quantizers as JSON (and optionally DOT), and printing a
//! one-line JSON summary.
//!
//! String symbols form an alphabet in order of first appearance. Vector inputs and outputs are
//! quantized with RobustGNG. By default its parameters adapt to each column's data (κ = 1,
//! ε = 10⁻⁴ and the distance offset 10⁻² × the data's spread, λ = min(|D|, 1,000);
//! `quantize::Params::auto`), so the
//! first try works in any units; `--preset robot` gives the thesis's robot presets (input κ 1,
//! ε 10⁻³; output κ 10, ε 10⁻⁴, absolute), `--preset synthetic` its synthetic one, and the κ/ε
//! options override either. The robot presets were measured to fail on a §6.1 automaton at
//! unit scale (634 output symbols, one state) and at 10⁻³ scale (one input symbol). The machine
//! file stores the fitted prototypes, which is all that quantization (nearest prototype) and
//! Λ⁻¹ need.
//! A sequence of m steps gives m − 1 events (the last step has no next state).
use std::collections::HashMap;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use serde::{Deserialize, Serialize};

use crate::io::sequences::{Kind, SequencesFile, Symbol, read_sequences};
use crate::ssm::quantizer::{GngPreset, fit_robust_gng};
use crate::ssm::{ExtractParams, Machine, NearestPrototype, Sequence, SymbolQuantizer, extract};

/// An input or output alphabet: named symbols, or a vector quantizer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Alphabet {
    Symbols { names: Vec<String> },
    Vectors { quantizer: NearestPrototype },
}

impl Alphabet {
    pub fn len(&self) -> usize {
        match self {
            Alphabet::Symbols { names } => names.len(),
            Alphabet::Vectors { quantizer } => quantizer.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The symbol of a file entry; `None` for an unknown name. Vectors of the wrong kind are
    /// the caller's to refuse (see [`Alphabet::kind`]).
    pub fn symbol(&self, s: &Symbol) -> Option<usize> {
        match (self, s) {
            (Alphabet::Symbols { names }, Symbol::Name(n)) => names.iter().position(|m| m == n),
            (Alphabet::Vectors { quantizer }, Symbol::Vector(v)) => Some(quantizer.quantize(v)),
            _ => None,
        }
    }
    pub fn kind(&self) -> Kind {
        match self {
            Alphabet::Symbols { .. } => Kind::Names,
            Alphabet::Vectors { quantizer } => Kind::Vectors(quantizer.dim()),
        }
    }
    /// Symbol names for DOT output.
    pub fn names(&self) -> Vec<String> {
        match self {
            Alphabet::Symbols { names } => names.clone(),
            Alphabet::Vectors { quantizer } => {
                (0..quantizer.len()).map(|i| format!("v{i}")).collect()
            }
        }
    }
}

/// What `extract` writes and `parse` reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MachineFile {
    pub inputs: Alphabet,
    pub outputs: Alphabet,
    pub machine: Machine,
}

/// RobustGNG parameters of the vector alphabets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ExtractPreset {
    /// Adapted to the data: κ 1, ε 1e-4 × the data's spread (RMS of the per-dimension standard
    /// deviations), the synthetic schedule, λ = min(points, 1000).
    Auto,
    /// The thesis's robot presets: inputs κ 1, ε 1e-3; outputs κ 10, ε 1e-4 (absolute units).
    Robot,
    /// The thesis's synthetic preset for both: κ 1, ε 1e-4 (absolute units).
    Synthetic,
}

#[derive(Args, Debug, Clone)]
pub struct ExtractArgs {
    /// Sequences file (JSON lines: {"steps": [{"input", "state", "output"}, …]}).
    #[arg(long)]
    pub input: PathBuf,
    /// Where to write the machine (JSON, reloadable).
    #[arg(long)]
    pub output: PathBuf,
    /// Extract a Moore machine (output on the state) instead of a Mealy machine.
    #[arg(long)]
    pub moore: bool,
    /// Also write the machine as Graphviz DOT.
    #[arg(long)]
    pub dot: Option<PathBuf>,
    /// Complete split (recursive) instead of the thesis's basic split.
    #[arg(long)]
    pub complete_split: bool,
    /// Iterations without improvement before stopping (thesis: 5).
    #[arg(long, default_value_t = 5)]
    pub tau: usize,
    /// Cap on the number of states.
    #[arg(long, default_value_t = 20_000)]
    pub max_states: usize,
    /// Cap on the extraction time, seconds.
    #[arg(long, default_value_t = 600.0)]
    pub max_seconds: f64,
    /// Seed of the RobustGNG quantizers.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// RobustGNG parameters of vector inputs and outputs: `auto` adapts κ and ε to each
    /// column's data (its spread), so that the first try works in any units.
    #[arg(long, value_enum, default_value_t = ExtractPreset::Auto)]
    pub preset: ExtractPreset,
    /// RobustGNG κ (MDL error weight) of the input quantizer [default: from --preset; auto: 1].
    #[arg(long)]
    pub input_kappa: Option<f64>,
    /// RobustGNG ε (MDL precision, the inputs' units) of the input quantizer [default: from
    /// --preset; auto: 1e-4 × the inputs' spread].
    #[arg(long)]
    pub input_epsilon: Option<f64>,
    /// RobustGNG κ of the output quantizer [default: from --preset; auto: 1].
    #[arg(long)]
    pub output_kappa: Option<f64>,
    /// RobustGNG ε of the output quantizer (the outputs' units) [default: from --preset; auto:
    /// 1e-4 × the outputs' spread].
    #[arg(long)]
    pub output_epsilon: Option<f64>,
}

fn alphabet(
    file: &SequencesFile,
    outputs: bool,
    preset: ExtractPreset,
    kappa: Option<f64>,
    epsilon: Option<f64>,
    seed: u64,
) -> Result<Alphabet> {
    let col = |s: &crate::io::sequences::RawSequence| -> Vec<Symbol> {
        if outputs {
            s.outputs.clone()
        } else {
            s.inputs.clone()
        }
    };
    let kind = if outputs {
        file.output_kind
    } else {
        file.input_kind
    };
    match kind {
        Kind::Names => {
            let mut names: Vec<String> = Vec::new();
            let mut seen: HashMap<String, usize> = HashMap::new();
            for s in &file.sequences {
                for sym in col(s) {
                    if let Symbol::Name(n) = sym
                        && !seen.contains_key(&n)
                    {
                        seen.insert(n.clone(), names.len());
                        names.push(n);
                    }
                }
            }
            Ok(Alphabet::Symbols { names })
        }
        Kind::Vectors(dim) => {
            let mut rows = Vec::new();
            for s in &file.sequences {
                for sym in col(s) {
                    if let Symbol::Vector(v) = sym {
                        rows.extend(v);
                    }
                }
            }
            let preset = match (preset, outputs) {
                (ExtractPreset::Auto, _) => GngPreset::Auto,
                (ExtractPreset::Synthetic, _) => GngPreset::Synthetic,
                (ExtractPreset::Robot, true) => GngPreset::RobotOutput,
                (ExtractPreset::Robot, false) => GngPreset::RobotInput,
            };
            let quantizer = fit_robust_gng(&rows, dim, preset, kappa, epsilon, seed)?;
            Ok(Alphabet::Vectors { quantizer })
        }
    }
}

/// Converts the file's sequences to symbol sequences (m steps → m − 1 events).
pub fn to_sequences(file: &SequencesFile, inputs: &Alphabet, outputs: &Alphabet) -> Vec<Sequence> {
    file.sequences
        .iter()
        .map(|s| {
            let n = s.len() - 1;
            Sequence {
                states: s.states.clone(),
                inputs: s.inputs[..n]
                    .iter()
                    .map(|x| inputs.symbol(x).unwrap_or(0))
                    .collect(),
                outputs: s.outputs[..n]
                    .iter()
                    .map(|y| outputs.symbol(y).unwrap_or(0))
                    .collect(),
            }
        })
        .collect()
}

pub fn run_extract(args: &ExtractArgs) -> Result<()> {
    let text = std::fs::read_to_string(&args.input)
        .with_context(|| format!("reading {}", args.input.display()))?;
    let file =
        read_sequences(&text).map_err(|e| anyhow::anyhow!("{}: {e}", args.input.display()))?;
    let inputs = alphabet(
        &file,
        false,
        args.preset,
        args.input_kappa,
        args.input_epsilon,
        args.seed,
    )?;
    let outputs = alphabet(
        &file,
        true,
        args.preset,
        args.output_kappa,
        args.output_epsilon,
        args.seed,
    )?;
    let seqs = to_sequences(&file, &inputs, &outputs);
    let params = ExtractParams {
        moore: args.moore,
        tau: args.tau,
        max_states: args.max_states,
        max_seconds: args.max_seconds,
        complete_split: args.complete_split,
        ..ExtractParams::default()
    };
    let ex = extract(&seqs, file.state_dim, inputs.len(), outputs.len(), &params)
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.input.display()))?;
    if let Some(dot) = &args.dot {
        let text = ex
            .machine
            .to_dot(Some(&inputs.names()), Some(&outputs.names()), 0.0);
        std::fs::write(dot, text).with_context(|| format!("writing {}", dot.display()))?;
    }
    let summary = serde_json::json!({
        "states": ex.machine.n_states(),
        "input_symbols": inputs.len(),
        "output_symbols": outputs.len(),
        "iterations": ex.iterations,
        "best_iteration": ex.best_iteration,
        "stop": ex.stop.as_str(),
        "deterministic": ex.machine.is_deterministic(),
        "entropy": ex.machine.entropy(),
        "seconds": ex.seconds,
    });
    let mf = MachineFile {
        inputs,
        outputs,
        machine: ex.machine,
    };
    let json = serde_json::to_string(&mf)?;
    std::fs::write(&args.output, json)
        .with_context(|| format!("writing {}", args.output.display()))?;
    println!("{summary}");
    Ok(())
}
