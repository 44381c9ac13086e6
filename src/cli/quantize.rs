//! `pushlearn quantize` (RobustGNG on a CSV file) and `pushlearn experiment synthetic`
//! (the thesis's Tables 2–3 and Figs. 22–25).
use crate::experiments::synthetic::{self, Distribution, RunResult};
use crate::experiments::voronoi_svg;
use crate::io::csv::parse_points;
use crate::quantize::{Params, Points, RobustGng};
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum QuantizePreset {
    /// Adapted to the data: the synthetic schedule with κ 1, ε 1e-4 and the distance offset
    /// 1e-2 times the data's spread (root mean of the per-dimension variances), so the result
    /// does not depend on the data's units or offset.
    Auto,
    /// Thesis §4.2: η_s1 0.3, η_n 0.001, T_e 3, T_m 200, α 50, τ 30, θ 50, κ 1, ε 1e-4.
    Synthetic,
    /// Robot input spaces: η_s1 0.8, T_e 1, T_m 100, κ 1, ε 1e-3.
    RobotInput,
    /// Robot output spaces: as robot-input with κ 10, ε 1e-4.
    RobotOutput,
}

impl QuantizePreset {
    pub fn params(self, points: &Points) -> Params {
        match self {
            QuantizePreset::Auto => Params::auto(points.as_slice(), points.dim()),
            QuantizePreset::Synthetic => Params::synthetic(),
            QuantizePreset::RobotInput => Params::robot_input(),
            QuantizePreset::RobotOutput => Params::robot_output(),
        }
    }
}

/// Train a RobustGNG quantizer on a CSV file and print a JSON summary on stdout.
#[derive(Args, Debug)]
pub struct QuantizeArgs {
    /// CSV file of floats: one point per row, any dimension, an optional header row.
    #[arg(long, value_name = "FILE.csv")]
    pub input: PathBuf,
    /// Seed of the quantizer's random number generator (same seed, same result).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Parameter preset: adapted to the data, or the thesis's absolute presets.
    #[arg(long, value_enum, default_value_t = QuantizePreset::Auto)]
    pub preset: QuantizePreset,
    /// κ, weight of the error length in MDL (Eq. 20) [default: from the preset].
    #[arg(long)]
    pub kappa: Option<f64>,
    /// ε, data accuracy of MDL (Eq. 20), in the data's units [default: from the preset].
    #[arg(long)]
    pub epsilon: Option<f64>,
    /// λ, samples between MDL evaluations [default: the number of points, at most 1000].
    #[arg(long)]
    pub lambda: Option<usize>,
    /// Safety cap on the number of nodes [default: from the preset, 1000].
    #[arg(long)]
    pub max_nodes: Option<usize>,
    /// Safety cap on the epochs (passes of N samples) [default: from the preset].
    #[arg(long)]
    pub max_epochs: Option<usize>,
    /// Write the full quantizer as JSON here (reloadable; written atomically).
    #[arg(long, value_name = "MODEL.json")]
    pub output: Option<PathBuf>,
}

pub fn run_quantize(args: &QuantizeArgs) -> Result<()> {
    let text = std::fs::read_to_string(&args.input)
        .with_context(|| format!("cannot read {}", args.input.display()))?;
    let points =
        parse_points(&text).with_context(|| format!("bad input in {}", args.input.display()))?;
    let mut params = args.preset.params(&points);
    if let Some(k) = args.kappa {
        params.kappa = k;
    }
    if let Some(e) = args.epsilon {
        params.epsilon = e;
    }
    if let Some(l) = args.lambda {
        params.lambda = Some(l);
    }
    if let Some(m) = args.max_nodes {
        params.max_nodes = m;
    }
    if let Some(m) = args.max_epochs {
        params.max_epochs = m;
    }
    params.validate()?;
    let t0 = Instant::now();
    let q = RobustGng::fit(&points, &params, args.seed)?;
    let seconds = t0.elapsed().as_secs_f64();
    let protos: Vec<Vec<f64>> = q.prototypes().map(|p| p.to_vec()).collect();
    let summary = serde_json::json!({
        "nodes": q.len(),
        "dim": q.dim(),
        "points": points.len(),
        "prototypes": protos,
        "mse": q.mse(&points),
        "mdl": q.mdl(&points),
        "error_l": q.error_l(&points),
        "norm_error_l": q.norm_error_l(&points),
        "epochs": q.epochs(),
        "seconds": seconds,
        "seed": args.seed,
    });
    if let Some(out) = &args.output {
        write_atomically(out, serde_json::to_string(&q)?.as_bytes())?;
    }
    println!("{summary}");
    Ok(())
}

/// Write to a temporary file next to `path`, then rename: a reader never sees half a file.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .with_context(|| format!("{} is not a file path", path.display()))?
        .to_string_lossy()
        .into_owned();
    let tmp = path.with_file_name(format!(".{name}.tmp{}", std::process::id()));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("cannot write {}", path.display()));
    }
    Ok(())
}

/// Reproduce the thesis's Tables 2 and 3: nine synthetic 2-D distributions, clean and
/// noisy, a fresh data set per run.
#[derive(Args, Debug)]
pub struct SyntheticArgs {
    /// Runs per distribution and variant (each on a freshly drawn data set).
    #[arg(long, default_value_t = 10)]
    pub runs: usize,
    /// Write SVG figures (points, prototypes, Voronoi cells; MDL histories) into DIR.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Base seed for data sets and quantizers.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Only these distributions (comma-separated ids 1–9) [default: all nine].
    #[arg(long, value_delimiter = ',')]
    pub distributions: Vec<usize>,
    /// Also write every run's result as JSON lines to this file.
    #[arg(long, value_name = "FILE.jsonl")]
    pub json: Option<PathBuf>,
    /// RobustGNG parameters: the thesis's per distribution, or `auto`, the data-adapted
    /// defaults of `pushlearn quantize`.
    #[arg(long, value_enum, default_value_t = SyntheticParams::Thesis)]
    pub params: SyntheticParams,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SyntheticParams {
    Thesis,
    Auto,
}

pub fn run_synthetic(args: &SyntheticArgs) -> Result<()> {
    if args.runs == 0 {
        bail!("--runs must be at least 1");
    }
    let dists: Vec<Distribution> = if args.distributions.is_empty() {
        Distribution::all()
    } else {
        args.distributions
            .iter()
            .map(|&i| Distribution::thesis(i).with_context(|| format!("no distribution {i} (1–9)")))
            .collect::<Result<_>>()?
    };
    if let Some(dir) = &args.plots {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut all: Vec<RunResult> = Vec::new();
    for noisy in [false, true] {
        let mut rows = Vec::new();
        for d in &dists {
            let mut runs = Vec::new();
            for run in 0..args.runs {
                let (r, data, q) = synthetic::run_once(
                    d,
                    noisy,
                    run,
                    args.seed,
                    args.params == SyntheticParams::Auto,
                );
                eprintln!(
                    "distribution {} {} run {}: {} clusters, MSE {:.5}, {:.3} s, {} epochs",
                    d.id,
                    if noisy { "noisy" } else { "clean" },
                    run,
                    r.clusters_found,
                    r.mse,
                    r.seconds,
                    r.epochs
                );
                if run == 0
                    && let Some(dir) = &args.plots
                {
                    let tag = if noisy { "noisy" } else { "clean" };
                    let svg = voronoi_svg::quantization_svg(
                        &data,
                        &q,
                        &format!("distribution {} ({tag}): {} prototypes", d.id, q.len()),
                    );
                    write_atomically(&dir.join(format!("dist{}_{tag}.svg", d.id)), svg.as_bytes())?;
                    let svg = voronoi_svg::mdl_history_svg(
                        q.mdl_history(),
                        &format!("MDL history, distribution {} ({tag})", d.id),
                    )?;
                    write_atomically(
                        &dir.join(format!("dist{}_{tag}_mdl.svg", d.id)),
                        svg.as_bytes(),
                    )?;
                }
                runs.push(r);
            }
            rows.push(synthetic::table_row(d, noisy, &runs));
            all.extend(runs);
        }
        let title = if noisy {
            "Table 3 analogue: RobustGNG on noisy synthetic data sets"
        } else {
            "Table 2 analogue: RobustGNG on clean synthetic data sets"
        };
        println!("{}", synthetic::format_table(title, &rows, args.runs));
    }
    if let Some(path) = &args.json {
        let mut s = String::new();
        for r in &all {
            s.push_str(&serde_json::to_string(r)?);
            s.push('\n');
        }
        write_atomically(path, s.as_bytes())?;
    }
    Ok(())
}
