//! SVG figures of the pushing experiment, after the thesis's Figs. 35–39:
//! - `norm_error_l.svg`: normErrorL of the input quantizers over the iterations, one line per
//!   leaf region of the first run, each with the history inherited from its ancestors (Fig. 35a);
//! - `actions_<mode>.svg`: frequency of each of the 18 start poses in a sliding window of 20
//!   iterations (Figs. 35b–37): flat for online learning, shifting peaks for active learning;
//! - `pushes_<mode>.svg`: where the learners pushed over time, pooled over the repeats: the
//!   share of each start pose among the pushes of every 25 iterations, as a heat map, beside
//!   the entropy of the behaviour (slide / flip / tilt) of the random validation pushes from
//!   each start pose: how uncertain its outcome is (issue 11);
//! - `pushes_<mode>.csv`: the heat map's numbers, one row per 25 iterations, with the mean
//!   behaviour entropy of the start poses pushed in them: above the mean over all poses, the
//!   pushes favour poses whose outcome is uncertain;
//! - `rmse.svg`: one-step and long-term NRMSE against the training-set size with confidence
//!   intervals, beside persistence (Fig. 38);
//! - `trajectories.svg`: predicted against true object paths of a few validation pushes, top
//!   view (Fig. 39).
use std::path::Path;

use anyhow::Context;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::push::{LearningMode, PushReport};
use crate::features;

const WINDOW: usize = 20;

fn palette(i: usize) -> RGBColor {
    const C: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    C[i % C.len()]
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The series legend every figure carries.
fn draw_legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> DrawResult {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(())
}

fn norm_error_l(report: &PushReport, path: &Path) -> DrawResult {
    let Some(learner) = &report.example else {
        return Ok(());
    };
    let root = SVGBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let leaves = learner.leaves();
    let series: Vec<(usize, Vec<(f64, f64)>)> = leaves
        .iter()
        .take(10)
        .map(|&r| {
            let pts = learner
                .region(r)
                .map(|m| {
                    m.rewards
                        .iter()
                        .map(|p| (p.iteration as f64, p.norm_error_l))
                        .collect()
                })
                .unwrap_or_default();
            (r, pts)
        })
        .collect();
    let (x0, x1) = range(series.iter().flat_map(|s| s.1.iter().map(|p| p.0)));
    let (y0, y1) = range(series.iter().flat_map(|s| s.1.iter().map(|p| p.1)));
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "normErrorL of the input quantizer per region (with inherited history)",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc("iteration (trials learnt)")
        .y_desc("normErrorL (bits per point)")
        .draw()?;
    for (k, (r, pts)) in series.iter().enumerate() {
        let c = palette(k);
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))?
            .label(format!("region {r}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    draw_legend(&mut chart)?;
    root.present()?;
    Ok(())
}

fn action_frequencies(report: &PushReport, mode: LearningMode, path: &Path) -> DrawResult {
    let Some(trace) = report.traces.iter().find(|t| t.mode == Some(mode)) else {
        return Ok(());
    };
    let poses = trace.actions.iter().map(|a| a.1).max().map_or(0, |m| m + 1);
    let n = trace.actions.len();
    if n < WINDOW || poses == 0 {
        return Ok(());
    }
    let root = SVGBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "{} learning: start-pose frequency in a window of {WINDOW}",
                mode.as_str()
            ),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(WINDOW as f64..n as f64, 0.0..1.0)?;
    chart
        .configure_mesh()
        .x_desc("iteration")
        .y_desc("frequency")
        .draw()?;
    for pose in 0..poses {
        let pts: Vec<(f64, f64)> = (WINDOW..=n)
            .map(|end| {
                let hits = trace.actions[end - WINDOW..end]
                    .iter()
                    .filter(|a| a.1 == pose)
                    .count();
                (end as f64, hits as f64 / WINDOW as f64)
            })
            .collect();
        let c = palette(pose);
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(1)))?
            .label(format!("start {pose}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c));
    }
    draw_legend(&mut chart)?;
    root.present()?;
    Ok(())
}

/// Iterations per column of the push maps.
const MAP_BIN: usize = 25;

/// Entropy (bits) of the behaviour of the validation pushes from each start pose.
fn behaviour_entropy(report: &PushReport, poses: usize) -> Vec<f64> {
    let mut counts = vec![[0usize; 3]; poses];
    for t in &report.validation_example {
        let (Some(a), Some(b)) = (t.action, t.behavior) else {
            continue;
        };
        if a.start_pose < poses {
            let k = crate::trial::Behavior::ALL
                .iter()
                .position(|x| *x == b)
                .unwrap_or(0);
            counts[a.start_pose][k] += 1;
        }
    }
    counts
        .iter()
        .map(|c| {
            let n: usize = c.iter().sum();
            c.iter()
                .filter(|&&k| k > 0)
                .map(|&k| {
                    let p = k as f64 / n as f64;
                    p * (1.0 / p).log2()
                })
                .sum()
        })
        .collect()
}

/// Per [`MAP_BIN`] iterations, how many pushes of `mode`'s learners (pooled over the repeats)
/// started from each pose; `None` with fewer than `MAP_BIN` iterations.
fn push_counts(report: &PushReport, mode: LearningMode) -> Option<(Vec<Vec<usize>>, usize)> {
    let traces: Vec<_> = report
        .traces
        .iter()
        .filter(|t| t.mode == Some(mode))
        .collect();
    let poses = traces
        .iter()
        .flat_map(|t| t.actions.iter().map(|a| a.1))
        .max()
        .map_or(0, |m| m + 1);
    let n = traces.iter().map(|t| t.actions.len()).max().unwrap_or(0);
    if poses == 0 || n < MAP_BIN {
        return None;
    }
    let bins = n.div_ceil(MAP_BIN);
    let mut counts = vec![vec![0usize; poses]; bins];
    for t in &traces {
        for &(i, pose) in &t.actions {
            counts[(i / MAP_BIN).min(bins - 1)][pose] += 1;
        }
    }
    Some((counts, traces.len()))
}

fn push_table(report: &PushReport, mode: LearningMode, path: &Path) -> anyhow::Result<()> {
    let Some((counts, _)) = push_counts(report, mode) else {
        return Ok(());
    };
    let poses = counts[0].len();
    let entropy = behaviour_entropy(report, poses);
    let uniform = entropy.iter().sum::<f64>() / poses as f64;
    let mut csv = format!("# mean behaviour entropy over all start poses: {uniform:.4} bits\n");
    csv.push_str("# per start pose:");
    for h in &entropy {
        csv.push_str(&format!(" {h:.4}"));
    }
    csv.push('\n');
    csv.push_str("from,to,pushes,mean_entropy_bits");
    for pose in 0..poses {
        csv.push_str(&format!(",pose{pose}"));
    }
    csv.push('\n');
    for (b, c) in counts.iter().enumerate() {
        let total: usize = c.iter().sum();
        let weighted: f64 = c.iter().zip(&entropy).map(|(&k, h)| k as f64 * h).sum();
        csv.push_str(&format!(
            "{},{},{total},{:.4}",
            b * MAP_BIN,
            (b + 1) * MAP_BIN,
            weighted / total.max(1) as f64
        ));
        for &k in c {
            csv.push_str(&format!(",{:.4}", k as f64 / total.max(1) as f64));
        }
        csv.push('\n');
    }
    std::fs::write(path, csv).with_context(|| format!("writing {}", path.display()))
}

fn push_map(report: &PushReport, mode: LearningMode, path: &Path) -> DrawResult {
    let Some((counts, repeats)) = push_counts(report, mode) else {
        return Ok(());
    };
    let (bins, poses) = (counts.len(), counts[0].len());
    let top = counts
        .iter()
        .flat_map(|c| {
            let total: usize = c.iter().sum();
            c.iter().map(move |&k| k as f64 / total.max(1) as f64)
        })
        .fold(0.0f64, f64::max)
        .max(1e-9);
    let root = SVGBackend::new(path, (1000, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(800);
    let mut chart = ChartBuilder::on(&left)
        .caption(
            format!(
                "{} learning: share of each start pose per {MAP_BIN} pushes ({} repeats; darkest {:.0}%)",
                mode.as_str(),
                repeats,
                100.0 * top
            ),
            ("sans-serif", 16),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..(bins * MAP_BIN) as f64, 0.0..poses as f64)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("iteration")
        .y_desc("start pose")
        .y_labels(poses.min(18))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .draw()?;
    for (b, c) in counts.iter().enumerate() {
        let total: usize = c.iter().sum();
        for (pose, &k) in c.iter().enumerate() {
            let share = k as f64 / total.max(1) as f64 / top;
            // White (never) to dark blue (the most frequent share of the figure).
            let mix = |lo: u8, hi: u8| (lo as f64 + share * (hi as f64 - lo as f64)).round() as u8;
            let color = RGBColor(mix(255, 8), mix(255, 48), mix(255, 107));
            let (x0, y0) = ((b * MAP_BIN) as f64, pose as f64);
            chart.draw_series(std::iter::once(Rectangle::new(
                [(x0, y0), (x0 + MAP_BIN as f64, y0 + 1.0)],
                color.filled(),
            )))?;
        }
    }
    let entropy = behaviour_entropy(report, poses);
    let mut side = ChartBuilder::on(&right)
        .caption("behaviour entropy", ("sans-serif", 14))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(10)
        .build_cartesian_2d(0.0..(3f64).log2(), 0.0..poses as f64)?;
    side.configure_mesh()
        .disable_mesh()
        .x_desc("bits (validation pushes)")
        .x_labels(3)
        .y_labels(0)
        .draw()?;
    side.draw_series(entropy.iter().enumerate().map(|(pose, &h)| {
        Rectangle::new(
            [(0.0, pose as f64 + 0.15), (h, pose as f64 + 0.85)],
            RGBColor(214, 39, 40).filled(),
        )
    }))?;
    root.present()?;
    Ok(())
}

fn rmse(report: &PushReport, path: &Path) -> DrawResult {
    if report.results.is_empty() {
        return Ok(());
    }
    let root = SVGBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let (x0, x1) = range(report.results.iter().map(|r| r.trials as f64));
    let (_, y1) = range(report.results.iter().flat_map(|r| {
        [
            r.nrmse_step + r.nrmse_step_ci,
            r.nrmse_long + r.nrmse_long_ci,
            r.persistence_step,
            r.persistence_long,
        ]
    }));
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Normalised RMSE against training-set size (mean ± 1.96·s/√n)",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, 0.0..y1)?;
    chart
        .configure_mesh()
        .x_desc("training trials")
        .y_desc("NRMSE")
        .draw()?;
    let mut k = 0;
    for mode in [LearningMode::Online, LearningMode::Active] {
        let rows: Vec<_> = report.results.iter().filter(|r| r.mode == mode).collect();
        if rows.is_empty() {
            continue;
        }
        for (what, get, ci) in [
            (
                "one-step",
                (|r: &&super::push::PushResult| r.nrmse_step)
                    as fn(&&super::push::PushResult) -> f64,
                (|r: &&super::push::PushResult| r.nrmse_step_ci)
                    as fn(&&super::push::PushResult) -> f64,
            ),
            ("long-term", |r| r.nrmse_long, |r| r.nrmse_long_ci),
            ("persistence one-step", |r| r.persistence_step, |_| 0.0),
            ("persistence long-term", |r| r.persistence_long, |_| 0.0),
        ] {
            let c = palette(k);
            k += 1;
            let pts: Vec<(f64, f64)> = rows.iter().map(|r| (r.trials as f64, get(r))).collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))?
                .label(format!("{} {what}", mode.as_str()))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
            chart.draw_series(rows.iter().map(|r| {
                let (x, y, e) = (r.trials as f64, get(r), ci(r));
                ErrorBar::new_vertical(x, y - e, y, y + e, c.filled(), 8)
            }))?;
        }
    }
    draw_legend(&mut chart)?;
    root.present()?;
    Ok(())
}

fn trajectories(report: &PushReport, path: &Path) -> DrawResult {
    let Some(learner) = &report.example else {
        return Ok(());
    };
    // One push of each behaviour where the validation set has one.
    let labels = &learner.params().labels;
    let mut chosen = Vec::new();
    for b in crate::trial::Behavior::ALL {
        if let Some(t) = report
            .validation_example
            .iter()
            .find(|t| t.behavior.unwrap_or_else(|| features::behavior(t, labels)) == b)
        {
            chosen.push((b, t));
        }
    }
    if chosen.is_empty() {
        return Ok(());
    }
    let root = SVGBackend::new(path, (400 * chosen.len() as u32, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, chosen.len()));
    for (panel, (behavior, trial)) in panels.iter().zip(&chosen) {
        let finger: Vec<_> = trial.steps.iter().map(|s| s.finger).collect();
        let truth: Vec<(f64, f64)> = trial
            .steps
            .iter()
            .map(|s| (s.object[0], s.object[1]))
            .collect();
        let long: Vec<(f64, f64)> = learner
            .predict_trajectory(&trial.motor_command, &trial.steps[0].object, &finger)
            .map(|f| f.objects.iter().map(|o| (o[0], o[1])).collect())
            .unwrap_or_default();
        let step: Vec<(f64, f64)> = (1..trial.steps.len().saturating_sub(1))
            .filter_map(|t| {
                learner
                    .predict_step(&trial.motor_command, &trial.steps[..=t])
                    .ok()
            })
            .map(|f| (f.object[0], f.object[1]))
            .collect();
        let all = truth.iter().chain(&long).chain(&step);
        let (x0, x1) = range(all.clone().map(|p| p.0));
        let (y0, y1) = range(all.map(|p| p.1));
        let half = ((x1 - x0).max(y1 - y0)) / 2.0;
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!("{} (top view, m)", behavior.as_str()),
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)?;
        chart.configure_mesh().draw()?;
        for (pts, c, name) in [
            (truth, BLACK, "true"),
            (step, palette(0), "one-step"),
            (long, palette(3), "long-term"),
        ] {
            chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 2, c.filled())))?;
        }
        draw_legend(&mut chart)?;
    }
    root.present()?;
    Ok(())
}

/// Writes every figure into `dir`.
pub fn write_all(report: &PushReport, dir: &Path) -> anyhow::Result<()> {
    let wrap = |r: DrawResult, name: &str| {
        r.map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("drawing {name}"))
    };
    wrap(
        norm_error_l(report, &dir.join("norm_error_l.svg")),
        "norm_error_l.svg",
    )?;
    for mode in [LearningMode::Online, LearningMode::Active] {
        let name = format!("actions_{}.svg", mode.as_str());
        wrap(action_frequencies(report, mode, &dir.join(&name)), &name)?;
        let name = format!("pushes_{}.svg", mode.as_str());
        wrap(push_map(report, mode, &dir.join(&name)), &name)?;
        push_table(
            report,
            mode,
            &dir.join(format!("pushes_{}.csv", mode.as_str())),
        )?;
    }
    wrap(rmse(report, &dir.join("rmse.svg")), "rmse.svg")?;
    wrap(
        trajectories(report, &dir.join("trajectories.svg")),
        "trajectories.svg",
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::push::PushTrace;
    use crate::trial::{Action, Behavior, Trial};

    fn validation(pose: usize, behavior: Behavior) -> Trial {
        Trial {
            motor_command: [0.0; 6],
            action: Some(Action {
                start_pose: pose,
                angle_deg: 90.0,
            }),
            steps: Vec::new(),
            behavior: Some(behavior),
            symbols: None,
        }
    }

    #[test]
    fn the_push_table_weighs_each_window_by_the_entropy_of_the_poses_pushed() {
        // Pose 0 always slides (0 bits); pose 1 slides or flips evenly (1 bit).
        let report = PushReport {
            validation_example: vec![
                validation(0, Behavior::Sliding),
                validation(0, Behavior::Sliding),
                validation(1, Behavior::Sliding),
                validation(1, Behavior::Flipping),
            ],
            traces: vec![PushTrace {
                mode: Some(LearningMode::Active),
                repeat: 0,
                rewards: Vec::new(),
                // The first window pushes pose 1 only, the second alternates (13 of its 25 on pose 1).
                actions: (0..2 * MAP_BIN)
                    .map(|i| (i, if i < MAP_BIN { 1 } else { i % 2 }))
                    .collect(),
            }],
            ..PushReport::default()
        };
        let dir = std::env::temp_dir().join(format!("pushlearn-push-table-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("pushes_active.csv");
        push_table(&report, LearningMode::Active, &path).unwrap();
        let csv = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(
            lines[0],
            "# mean behaviour entropy over all start poses: 0.5000 bits"
        );
        assert_eq!(lines[1], "# per start pose: 0.0000 1.0000");
        assert_eq!(lines[2], "from,to,pushes,mean_entropy_bits,pose0,pose1");
        assert_eq!(lines[3], "0,25,25,1.0000,0.0000,1.0000");
        assert_eq!(lines[4], "25,50,25,0.5200,0.4800,0.5200");
        // Online has no trace: no table.
        let online = dir.join("pushes_online.csv");
        push_table(&report, LearningMode::Online, &online).unwrap();
        assert!(!online.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
