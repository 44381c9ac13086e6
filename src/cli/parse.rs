//! `pushlearn parse`: predicts, for every step of every sequence of a sequences file, the
//! distribution of its output given state(0) and the inputs up to that step (Eqs. 33–36),
//! one JSON line per sequence. `--filter` also conditions on each observed output once it has
//! been predicted. Unknown input symbols make the mass vanish (empty prediction, re-anchored at
//! the next step); unknown observed outputs are not filtered on.
use std::path::PathBuf;

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use serde_json::json;

use super::extract::{Alphabet, MachineFile};
use crate::io::sequences::{Kind, read_sequences};
use crate::ssm::{SymbolQuantizer, parse_sequence};

#[derive(Args, Debug, Clone)]
pub struct ParseArgs {
    /// Machine file written by `pushlearn extract`.
    #[arg(long)]
    pub machine: PathBuf,
    /// Sequences file (same format as for `extract`).
    #[arg(long)]
    pub input: PathBuf,
    /// Condition on the observed outputs (filtering) instead of plain propagation.
    #[arg(long)]
    pub filter: bool,
}

fn kind_name(k: Kind) -> String {
    match k {
        Kind::Names => "string symbols".into(),
        Kind::Vectors(d) => format!("vectors of {d} numbers"),
    }
}

/// Loads and checks a machine file.
pub fn load_machine(path: &std::path::Path) -> Result<MachineFile> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mf: MachineFile = serde_json::from_str(&text)
        .map_err(|e| anyhow!("{}: not a machine file: {e}", path.display()))?;
    mf.machine
        .check()
        .map_err(|e| anyhow!("{}: inconsistent machine: {e}", path.display()))?;
    if mf.machine.n_inputs() != mf.inputs.len() || mf.machine.n_outputs() != mf.outputs.len() {
        bail!("{}: the alphabets do not match the machine", path.display());
    }
    Ok(mf)
}

pub fn run_parse(args: &ParseArgs) -> Result<()> {
    let mf = load_machine(&args.machine)?;
    let text = std::fs::read_to_string(&args.input)
        .with_context(|| format!("reading {}", args.input.display()))?;
    let file = read_sequences(&text).map_err(|e| anyhow!("{}: {e}", args.input.display()))?;
    let first = file.sequences.first().map_or(1, |s| s.line);
    let m = &mf.machine;
    if file.state_dim != m.state_dim() {
        bail!(
            "{}: line {first}, field `steps[0].state`: {} numbers, the machine's states have {}",
            args.input.display(),
            file.state_dim,
            m.state_dim()
        );
    }
    for (kind, alpha, field) in [
        (file.input_kind, &mf.inputs, "input"),
        (file.output_kind, &mf.outputs, "output"),
    ] {
        if kind != alpha.kind() {
            bail!(
                "{}: line {first}, field `steps[0].{field}`: {} here, the machine was extracted with {}",
                args.input.display(),
                kind_name(kind),
                kind_name(alpha.kind())
            );
        }
    }
    let mut out = String::new();
    for s in &file.sequences {
        let inputs: Vec<usize> = s
            .inputs
            .iter()
            .map(|x| mf.inputs.symbol(x).unwrap_or(usize::MAX))
            .collect();
        let outputs: Vec<usize> = s
            .outputs
            .iter()
            .map(|y| mf.outputs.symbol(y).unwrap_or(usize::MAX))
            .collect();
        let steps = parse_sequence(m, &s.states, &inputs, Some(&outputs), args.filter);
        let steps: Vec<_> = steps
            .iter()
            .map(|st| {
                let outs: Vec<_> = st
                    .outputs
                    .iter()
                    .map(|&(y, p)| match &mf.outputs {
                        Alphabet::Symbols { names } => {
                            json!({"symbol": names[y], "prototype": null, "p": p})
                        }
                        Alphabet::Vectors { quantizer } => {
                            json!({"symbol": y, "prototype": quantizer.prototype(y), "p": p})
                        }
                    })
                    .collect();
                json!({"outputs": outs, "entropy": st.entropy, "reanchored": st.reanchored})
            })
            .collect();
        out.push_str(&json!({ "steps": steps }).to_string());
        out.push('\n');
    }
    print!("{out}");
    Ok(())
}
