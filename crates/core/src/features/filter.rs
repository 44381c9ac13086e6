//! Robust filtering of tracked object poses before they become features (DESIGN §9; the thesis's
//! real scenario, §6.2, fed tracker poses straight into Defs. 7–9).
//!
//! A camera tracker jitters (≈ 1 mm, 0.6°) and now and then loses the object (outliers of
//! centimetres). Raw, that noise lands three times in every event: in i(t) through b(t−1), in
//! s(t) = b(t) and in o(t) = b(t) ⊖ b(t+1). Two filters:
//!
//! - [`smooth_trial`], for training (non-causal, the whole trial is known): per pose
//!   coordinate (positions, and Euler angles unwrapped along the trial), an outlier gate
//!   against the median of the neighbours' linear predictions (a sample farther than `gate`
//!   noise deviations from it is replaced by it), then a local quadratic least-squares fit
//!   (Savitzky–Golay) over a centred window of 2h + 1 poses, shifted inwards at the trial's
//!   start and end. The width is chosen per trial and coordinate by the Bayesian information
//!   criterion (Schwarz 1978) with the scene's estimated noise σ²: the h of least
//!   RSS(h) + ln(n)·σ²·tr H(h), H the smoother's hat matrix (tr H its degrees of freedom), n
//!   the trial's poses. A slide's steady motion takes a wide window; the few poses of a fall
//!   (a polyflap turning up to 18° per step, then stopping on the table) a narrow one. Mallows'
//!   Cp (1973), the penalty 2 in place of ln(n) ≈ 3.7 and an unbiased estimate of the smoothed
//!   poses' squared error, chose narrower windows, whose leftover jitter the maps learnt as
//!   motion: on the protocol with `--noise` the BIC took the one-step error from
//!   2.060 to 2.033 mm (fixed scene) and from 2.218 to 2.165 mm (varied); Stein's unbiased
//!   estimate of the smoothed *motions'* error did worse than either (README, "Seventeenth
//!   round").
//! - For a query's observed history (causal: only the past is known) the filter needs a model of
//!   the motion, and the learner has one: `learning::predict` runs a predictor-corrector over the
//!   last `causal_window` poses, its predictions from the region's local maps, each observation
//!   pulled towards by a gain unless it is farther than `gate` deviations of the innovation (an
//!   outlier, ignored). Measured on 30 noisy simulated pushes, a causal local linear fit of the
//!   last 8 poses was worse than the raw poses (4.4 mm against 1.8 mm): it lags behind every
//!   acceleration, and extrapolations from noisy poses make a poor gate.
//! - The gain and the gate adapt to how well the maps predict this push ([`Innovations`]), as
//!   an innovation-based adaptive Kalman filter does (Mehra 1970; Mohamed & Schwarz 1999): the
//!   innovation d = observation − prediction has variance S = P + R, the model's error P plus
//!   the tracker's R. S is estimated from the push's own recent innovations, the gain is the
//!   Kalman gain 1 − R/S once S exceeds R by more than chance (1 − m·R/S, at least `gain`,
//!   [`FilterParams::innovation_margin`]), and the gate is `gate` deviations √S of the
//!   innovation (S starts at R/(1 − gain), the variance the minimum gain assumes). Where the
//!   maps are right (a slide) this is the fixed-gain filter; where they are not (a polyflap
//!   falling over turns up to 18° per step, far more than a region's handful of trials shows
//!   its maps) the observations are trusted and are not mistaken for outliers, which a gate in
//!   tracker deviations alone did, replacing good observations by bad predictions. The
//!   innovation that reveals the error counts in its own gain. The innovations find a fall one
//!   step late, so the step's own predicted motion sets a floor under S as well: a map's error
//!   grows with the motion it predicts (P = β²·ô², [`FilterParams::motion_error`]).
//!
//! Whether to filter at all is decided from the data ([`NoiseLevel::estimate`]): the robust
//! standard deviation of the second differences of positions, 1.4826·median|Δ²p|/√6, is the
//! jitter of white noise and ≈ 0 on clean (simulated) tracks, whose poses move smoothly or not at
//! all. Filtering clean poses would only blur the contacts, so below `min_noise` nothing is done.
use serde::{Deserialize, Serialize};

use crate::geometry::angle_diff;
use crate::trial::{Pose, Trial};

/// The tracker noise of a scene, estimated from its first trials.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoiseLevel {
    /// Standard deviation of one position coordinate (m).
    pub position: f64,
    /// Standard deviation of one Euler angle (rad).
    pub angle: f64,
}

impl NoiseLevel {
    /// Robust estimate from the object poses of `trials`.
    pub fn estimate(trials: &[Trial]) -> NoiseLevel {
        let mut pos = Vec::new();
        let mut ang = Vec::new();
        for t in trials {
            let s = &t.steps;
            for w in s.windows(3) {
                for k in 0..3 {
                    pos.push((w[2].object[k] - 2.0 * w[1].object[k] + w[0].object[k]).abs());
                    let a = angle_diff(w[2].object[k + 3], w[1].object[k + 3]);
                    let b = angle_diff(w[1].object[k + 3], w[0].object[k + 3]);
                    ang.push((a - b).abs());
                }
            }
        }
        let robust = |v: &mut Vec<f64>| {
            if v.is_empty() {
                return 0.0;
            }
            let mid = v.len() / 2;
            let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
            1.4826 * *m / 6f64.sqrt()
        };
        NoiseLevel {
            position: robust(&mut pos),
            angle: robust(&mut ang),
        }
    }
}

/// How tracked poses are filtered.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FilterParams {
    /// `Some(true)` / `Some(false)` force the filters on / off; `None` decides from the scene's
    /// estimated noise (on when the position noise exceeds `min_noise`).
    pub enabled: Option<bool>,
    /// Position noise (m) above which the filters turn on by themselves.
    pub min_noise: f64,
    /// Largest half-width h of the training smoother's window (2h + 1 poses); the width is
    /// chosen below it by the BIC (see the module docs).
    pub half_window: usize,
    /// Poses of a query's history that the causal filter runs over.
    pub causal_window: usize,
    /// Gain of the causal filter's correction towards each observation (0: trust the model,
    /// 1: trust the tracker).
    pub gain: f64,
    /// Outlier gate, in noise standard deviations from the running median (the causal filter:
    /// in standard deviations of its innovations, see [`Innovations`]).
    pub gate: f64,
    /// Weight α of the newest squared innovation in the causal filter's estimate of their
    /// variance S (an exponential mean); 0 keeps S at its start, the gain at `gain`.
    pub innovation_weight: f64,
    /// How far S must exceed the tracker's variance R before it raises the gain above `gain`:
    /// the gain is 1 − margin·R/S. S is a mean over few innovations (with α = 0.3 about six
    /// poses of three coordinates, ±34% by chance alone), and a gain of 1 − R/S rose with
    /// every chance excess, pulling the estimate towards jittery observations; 1.44 is 1.3
    /// of those deviations. A fall's S is many times R and still trusts the tracker.
    pub innovation_margin: f64,
    /// β of positions and of angles: the causal filter takes the maps' error deviation on a
    /// step as β times the motion they predict for it, P = β²·ô² ([`Innovations::expect_motion`]),
    /// so S is at least R + P. A position step's error (its direction as much as its length)
    /// spreads over the three coordinates, so positions take the mean square of the predicted
    /// step; an Euler angle takes its own rate, since a fall turns about one axis. 0 turns it off.
    pub motion_error: [f64; 2],
    /// A filtered one-step prediction, or the start of a long-term rollout in a filtered
    /// scene, whose tilt is within this angle (rad) of a rest pose of the trials lies on that
    /// face: its height and tilt are the face's, its x, y and yaw its own
    /// ([`crate::learning::rest_poses`]). A resting or sliding object keeps its face, and the
    /// face's height and tilt, averaged over many trials' last poses, are far more precise than
    /// a jittery track's; clean tracks are never snapped (there the prediction is already
    /// closer to the truth than the face's mean). A rollout's later poses are not: a fall
    /// starts on its face. 0 turns it off.
    pub face_snap: f64,
}

impl Default for FilterParams {
    fn default() -> Self {
        FilterParams {
            enabled: None,
            // 0.05 mm: ten times below a good tracker's jitter, far above a simulator's.
            min_noise: 5e-5,
            // Noisy scenes, 300 trials seed 3, 200 validation trials: a fixed h = 4 (before)
            // gave long-term 4.99 / 7.85 mm (fixed / varied scene), a fixed h = 12 4.84 / 7.93,
            // Cp up to 8 / 12 / 20 3.52 / 3.29 / 3.33 and 7.80 / 7.77 / 7.78; README, "Sixth round".
            half_window: 12,
            causal_window: 12,
            // Session 28 (README, "Sixteenth round"): 0.4 held a resting or steadily sliding
            // object's estimate at half a tracker deviation. 150 noisy fixed-scene pushes,
            // one-step 2.165 mm at 0.4, 2.132 / 2.127 / 2.127 / 2.133 at 0.3 / 0.25 / 0.2 / 0.1.
            gain: 0.2,
            // The gate compares a pose with extrapolations from its noisy neighbours (≈ 2.4σ
            // apart for white noise): 6σ keeps good poses and still catches the centimetre
            // outliers of a lost track.
            gate: 6.0,
            // A memory of about three poses: a fall's innovations grow within two steps. On
            // the noisy varied scene (300 trials, 150 validation trials) 0.15 / 0.3 / 0.5 gave
            // one-step 2.271° / 2.186° / 2.167° (fixed gain: 2.545°); README, "Sixth round".
            innovation_weight: 0.3,
            // Session 29 (README, "Seventeenth round"), the protocol with `--noise`:
            // one-step 2.033 → 1.979 mm (fixed scene), 2.165 → 2.147 mm (varied); a margin of
            // 2 was worse than 1.44 on 150 noisy varied pushes (2.169 against 2.150 mm).
            innovation_margin: 1.44,
            // Session 21 (README, "Twelfth round"): the maps' error on a fall (up to 18° per
            // step) is found by its innovations one step late. On the noisy varied scene
            // (`experiment push --trials 300 --repeats 3 --validation-sets 1 --validation-trials
            // 200 --seed 5 --noise`) one-step went from 2.4516 mm / 1.857° to 2.4315 / 1.753°
            // with β = 0.5 on the mean square of all six, 2.4570 / 1.718° with β = 1 per
            // coordinate, and 2.4279 / 1.718° with this (k-NN 2.5667 mm / 1.724°).
            motion_error: [0.5, 1.0],
            // Session 28 (README, "Sixteenth round"), 150 noisy fixed-scene pushes: one-step
            // 2.165 mm / 0.899° unsnapped, 2.111 / 2.096 / 2.091 mm within 1° / 2° / 4°; with
            // the gain and the smoother's end, 2.042 mm / 0.756° within 4°, 2.037 mm / 1.190°
            // within 8° (the starts of falls put on the face).
            face_snap: 4f64.to_radians(),
        }
    }
}

impl FilterParams {
    /// Whether to filter poses of a scene with noise `noise` (`None`: unknown, no filter).
    pub fn active(&self, noise: Option<&NoiseLevel>) -> bool {
        self.enabled
            .unwrap_or_else(|| noise.is_some_and(|n| n.position > self.min_noise))
    }
}

/// The causal filter's running estimate of its innovations' variance S, per coordinate group
/// (positions, angles), and the gain and gate it implies (see the module docs).
#[derive(Clone, Copy, Debug)]
pub struct Innovations {
    /// The tracker's noise variance R per group.
    noise: [f64; 2],
    /// The estimate of S per group.
    variance: [f64; 2],
    min_gain: f64,
    weight: f64,
    /// [`FilterParams::innovation_margin`].
    margin: f64,
    /// β of positions and of angles ([`FilterParams::motion_error`]).
    motion_share: [f64; 2],
    /// The maps' error variance P the current step's predicted motion implies, per coordinate.
    expected: [f64; 6],
}

impl Innovations {
    /// Starts where the gain is `params.gain`: S = R / (1 − gain).
    pub fn new(noise: &NoiseLevel, params: &FilterParams) -> Innovations {
        let noise = [
            noise.position.max(1e-9).powi(2),
            noise.angle.max(1e-9).powi(2),
        ];
        let min_gain = params.gain.clamp(0.0, 1.0);
        let start = 1.0 / (1.0 - min_gain).max(1e-3);
        Innovations {
            noise,
            variance: [noise[0] * start, noise[1] * start],
            min_gain,
            weight: params.innovation_weight.clamp(0.0, 1.0),
            margin: params.innovation_margin.max(0.0),
            motion_share: params.motion_error.map(|b| b.max(0.0)),
            expected: [0.0; 6],
        }
    }

    /// Sets the motion the maps predict for the next observation (positions, then angles).
    /// A map's error grows with the motion it predicts, so a fast step meets a larger gain and
    /// a wider gate before its innovation is seen (see [`FilterParams::motion_error`]).
    pub fn expect_motion(&mut self, motion: &[f64; 6]) {
        let [position, angle] = self.motion_share;
        let m2 = motion[..3].iter().map(|x| x * x).sum::<f64>() / 3.0;
        for k in 0..3 {
            self.expected[k] = position * position * m2;
            self.expected[k + 3] = angle * angle * motion[k + 3] * motion[k + 3];
        }
    }

    /// S for coordinate k: the innovations' estimate, at least what the expected motion
    /// implies (P + R).
    fn spread(&self, k: usize) -> f64 {
        let g = k / 3;
        self.variance[g].max(self.noise[g] + self.expected[k])
    }

    /// Adds an innovation that passed the gate (positions, then angles).
    pub fn update(&mut self, d: &[f64; 6]) {
        for (g, v) in self.variance.iter_mut().enumerate() {
            let d2 = d[3 * g..3 * g + 3].iter().map(|x| x * x).sum::<f64>() / 3.0;
            *v = (1.0 - self.weight) * *v + self.weight * d2;
        }
    }

    /// The gain of coordinate k: 1 − m·R/S with m the margin
    /// ([`FilterParams::innovation_margin`]), within [`FilterParams::gain`, 1].
    pub fn gain(&self, k: usize) -> f64 {
        let g = k / 3;
        (1.0 - self.margin * self.noise[g] / self.spread(k)).clamp(self.min_gain, 1.0)
    }

    /// The innovations' spread √S of coordinate k in tracker deviations √R (at least 1): the
    /// causal gate is `gate` innovation deviations, `gate` × this tracker deviations.
    pub fn widening(&self, k: usize) -> f64 {
        let g = k / 3;
        (self.spread(k) / self.noise[g]).sqrt().max(1.0)
    }
}

/// The object poses as 6 continuous series: angles unwrapped along the sequence.
fn series(poses: &[Pose]) -> [Vec<f64>; 6] {
    let mut out: [Vec<f64>; 6] = Default::default();
    for (t, p) in poses.iter().enumerate() {
        for k in 0..6 {
            let v = if k < 3 || t == 0 {
                p[k]
            } else {
                out[k][t - 1] + angle_diff(poses[t - 1][k], p[k])
            };
            out[k].push(v);
        }
    }
    out
}

fn median(v: &mut [f64]) -> f64 {
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

/// The median of the linear predictions of x[t] from its neighbours (see [`gate`]).
fn predicted(v: &[f64], t: usize, causal: bool) -> Option<f64> {
    let n = v.len();
    let mut c: Vec<f64> = Vec::with_capacity(3);
    if causal {
        if t >= 2 {
            c.push(2.0 * v[t - 1] - v[t - 2]);
        }
        if t >= 3 {
            c.push(1.5 * v[t - 1] - 0.5 * v[t - 3]);
            c.push(3.0 * v[t - 2] - 2.0 * v[t - 3]);
        }
    } else {
        if t >= 1 && t + 1 < n {
            c.push(0.5 * (v[t - 1] + v[t + 1]));
        }
        if t >= 2 {
            c.push(2.0 * v[t - 1] - v[t - 2]);
        }
        if t + 2 < n {
            c.push(2.0 * v[t + 1] - v[t + 2]);
        }
    }
    (!c.is_empty()).then(|| median(&mut c))
}

/// Replaces samples farther than `limit` from the median of their neighbours' linear
/// predictions. A median of predictions, not of values, because a moving object's own
/// neighbours are all on one side of it (a median of values gates the ends of every fast
/// motion). Non-causal: the mean of the two neighbours and the extrapolations from either side;
/// the worst sample is replaced first and the rest judged again, because an outlier spoils two
/// of its neighbours' three predictions. Causal: three extrapolations from the already gated
/// past, in time order.
fn gate(x: &mut [f64], limit: f64, causal: bool) {
    let n = x.len();
    if causal {
        for t in 0..n {
            if let Some(m) = predicted(x, t, true)
                && (x[t] - m).abs() > limit
            {
                x[t] = m;
            }
        }
        return;
    }
    for _ in 0..n {
        let worst = (0..n)
            .filter_map(|t| predicted(x, t, false).map(|m| (t, m, (x[t] - m).abs())))
            .max_by(|a, b| a.2.total_cmp(&b.2));
        match worst {
            Some((t, m, d)) if d > limit => x[t] = m,
            _ => break,
        }
    }
}

/// Least-squares polynomial (degree 1 or 2) through (u, y), evaluated at u = at.
// Gaussian elimination on a 3×3 system reads best with indices.
#[allow(clippy::needless_range_loop)]
fn poly_fit_at(u: &[f64], y: &[f64], degree: usize, at: f64) -> f64 {
    let n = u.len();
    if n == 0 {
        return f64::NAN;
    }
    let degree = degree.min(n - 1);
    if degree == 0 {
        return y.iter().sum::<f64>() / n as f64;
    }
    // Normal equations on powers of (u − at), so the answer is the constant coefficient.
    let m = degree + 1;
    let mut a = [[0.0; 3]; 3];
    let mut b = [0.0; 3];
    for (ui, yi) in u.iter().zip(y) {
        let d = ui - at;
        let pw = [1.0, d, d * d];
        for r in 0..m {
            b[r] += pw[r] * yi;
            for c in 0..m {
                a[r][c] += pw[r] * pw[c];
            }
        }
    }
    // Gaussian elimination (m ≤ 3, well conditioned for distinct integer u).
    for col in 0..m {
        let piv = a[col][col];
        if piv.abs() < 1e-12 {
            return y.iter().sum::<f64>() / n as f64;
        }
        for r in col + 1..m {
            let f = a[r][col] / piv;
            for c in col..m {
                a[r][c] -= f * a[col][c];
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = [0.0; 3];
    for r in (0..m).rev() {
        let mut s = b[r];
        for c in r + 1..m {
            s -= a[r][c] * x[c];
        }
        x[r] = s / a[r][r];
    }
    x[0]
}

/// Per pose coordinate, the outlier limit.
pub fn limits(noise: &NoiseLevel, params: &FilterParams) -> [f64; 6] {
    let p = params.gate * noise.position.max(1e-9);
    let a = params.gate * noise.angle.max(1e-9);
    [p, p, p, a, a, a]
}

/// The samples that smooth sample t: a centred window of 2h + 1, shifted inwards at the
/// trial's ends. A shortened window leaves the end poses raw (a quadratic through 3 points is
/// the points). Every trial starts at rest, the finger still approaching: raw there, the first
/// motion o(0) of every noisy trial was tracker noise, which the local maps learnt and a
/// rollout replayed as a 2 mm jump before the finger had touched anything. Every trial ends at
/// rest as well, and raw last poses taught the maps of the resting object a millimetre of
/// motion per step: on 150 noisy fixed-scene pushes the one-step prediction at the final rest
/// moved the object by 0.84 mm a step (shifted: 0.38 mm), where it moves by less than 0.05 mm
/// (README, "Sixteenth round"; the twelfth round kept the shortened end for long-term rollouts
/// that end in a fall, 7.09 against 7.12 mm on one diagnostic set).
fn window(n: usize, t: usize, h: usize) -> std::ops::Range<usize> {
    let w = (2 * h + 1).min(n);
    let start = t.saturating_sub(h).min(n - w);
    start..start + w
}

/// Local quadratic least squares over the [`window`] of each sample (Savitzky–Golay),
/// evaluated at the sample.
fn savitzky_golay(x: &[f64], h: usize) -> Vec<f64> {
    let n = x.len();
    let u: Vec<f64> = (0..n).map(|t| t as f64).collect();
    (0..n)
        .map(|t| {
            let r = window(n, t, h);
            poly_fit_at(&u[r.clone()], &x[r], 2, t as f64)
        })
        .collect()
}

/// The weight of sample t in its own smoothed value (the diagonal of the smoother's hat
/// matrix, whose trace the BIC needs): the fit of the indicator of t over its window.
fn leverage(n: usize, t: usize, h: usize) -> f64 {
    let r = window(n, t, h);
    let u: Vec<f64> = r.clone().map(|k| k as f64).collect();
    let e: Vec<f64> = r.map(|k| f64::from(u8::from(k == t))).collect();
    poly_fit_at(&u, &e, 2, t as f64)
}

fn rewrap(v: f64, k: usize) -> f64 {
    if k < 3 {
        v
    } else {
        crate::geometry::canonical(v)
    }
}

/// The trial with its object poses gated and smoothed (finger poses untouched).
pub fn smooth_trial(trial: &Trial, noise: &NoiseLevel, params: &FilterParams) -> Trial {
    let poses: Vec<Pose> = trial.steps.iter().map(|s| s.object).collect();
    let n = poses.len();
    let mut out = trial.clone();
    if n < 3 {
        return out;
    }
    let lim = limits(noise, params);
    let mut s = series(&poses);
    // tr H(h) depends on the trial's length alone: once for its six coordinates.
    let traces: Vec<(usize, f64)> = (1..=params.half_window.max(1))
        .map(|h| (h, (0..n).map(|t| leverage(n, t, h)).sum()))
        .collect();
    let penalty = (n as f64).ln();
    for (k, x) in s.iter_mut().enumerate() {
        gate(x, lim[k], false);
        let variance = (lim[k] / params.gate).powi(2);
        let smoothed = traces
            .iter()
            .map(|&(h, trace)| {
                let y = savitzky_golay(x, h);
                let rss: f64 = y.iter().zip(x.iter()).map(|(a, b)| (a - b).powi(2)).sum();
                (rss + penalty * variance * trace, y)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, y)| y)
            .unwrap_or_else(|| x.clone());
        for (t, v) in smoothed.into_iter().enumerate() {
            out.steps[t].object[k] = rewrap(v, k);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trial::Step;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn trial(poses: Vec<Pose>) -> Trial {
        Trial {
            motor_command: [0.0; 6],
            action: None,
            steps: poses
                .into_iter()
                .map(|object| Step {
                    finger: [0.0; 6],
                    object,
                })
                .collect(),
            behavior: None,
            symbols: None,
        }
    }

    fn moving(n: usize) -> Vec<Pose> {
        // Accelerating along x, turning about z across the ±π seam.
        (0..n)
            .map(|t| {
                let t = t as f64;
                [
                    1e-4 * t * t,
                    0.002 * t,
                    0.01,
                    0.0,
                    0.0,
                    crate::geometry::canonical(3.0 + 0.02 * t),
                ]
            })
            .collect()
    }

    #[test]
    fn noise_estimate_is_zero_on_smooth_tracks_and_sigma_on_jitter() {
        let clean = trial(moving(50));
        assert!(NoiseLevel::estimate(std::slice::from_ref(&clean)).position < 1e-6);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let jitter = Normal::new(0.0, 0.001).unwrap();
        let noisy: Vec<Trial> = (0..20)
            .map(|_| {
                let mut t = clean.clone();
                for s in &mut t.steps {
                    for k in 0..3 {
                        s.object[k] += jitter.sample(&mut rng);
                    }
                }
                t
            })
            .collect();
        let est = NoiseLevel::estimate(&noisy).position;
        assert!((est - 0.001).abs() < 0.0002, "{est}");
    }

    #[test]
    fn smoothing_removes_outliers_and_jitter_and_keeps_the_motion() {
        let truth = moving(50);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let jitter = Normal::new(0.0, 0.001).unwrap();
        let mut noisy = truth.clone();
        for p in &mut noisy {
            for v in p.iter_mut().take(3) {
                *v += jitter.sample(&mut rng);
            }
        }
        noisy[20][0] += 0.02;
        noisy[33][1] -= 0.015;
        let noise = NoiseLevel {
            position: 0.001,
            angle: 0.01,
        };
        let out = smooth_trial(&trial(noisy.clone()), &noise, &FilterParams::default());
        let err = |a: &[Pose]| -> f64 {
            a.iter()
                .zip(&truth)
                .map(|(p, q)| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt())
                .sum::<f64>()
                / a.len() as f64
        };
        let raw = err(&noisy);
        let filtered: Vec<Pose> = out.steps.iter().map(|s| s.object).collect();
        let smoothed = err(&filtered);
        assert!(smoothed < 0.6 * raw, "{smoothed} vs {raw}");
        // The yaw crossing ±π is smoothed as one continuous angle, not averaged across the seam.
        for (p, q) in filtered.iter().zip(&truth) {
            assert!(angle_diff(p[5], q[5]).abs() < 1e-9, "{} vs {}", p[5], q[5]);
        }
        // Clean tracks pass (almost) unchanged: a quadratic fit is exact on this motion.
        let clean = smooth_trial(&trial(truth.clone()), &noise, &FilterParams::default());
        for (s, q) in clean.steps.iter().zip(&truth) {
            assert!(
                (s.object[0] - q[0]).abs() < 1e-9,
                "{} vs {}",
                s.object[0],
                q[0]
            );
        }
    }

    #[test]
    fn innovations_at_the_tracker_noise_keep_the_minimum_gain_and_larger_ones_trust_the_tracker() {
        let noise = NoiseLevel {
            position: 0.001,
            angle: 0.01,
        };
        let params = FilterParams::default();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        // Maps as good as the minimum gain assumes: innovations of variance R / (1 − gain).
        let spread = 1.0 / (1.0 - params.gain).sqrt();
        let mut good = Innovations::new(&noise, &params);
        // Without the margin every chance excess of S over R raised the gain.
        let mut eager = Innovations::new(
            &noise,
            &FilterParams {
                innovation_margin: 1.0,
                ..params
            },
        );
        let (mut gain, mut eager_gain, mut widening) = (0.0, 0.0, 0.0);
        let n = 2000;
        for _ in 0..n {
            let d: [f64; 6] = std::array::from_fn(|k| {
                let sd = if k < 3 { noise.position } else { noise.angle };
                Normal::new(0.0, sd * spread).unwrap().sample(&mut rng)
            });
            good.update(&d);
            eager.update(&d);
            gain += good.gain(0) + good.gain(3);
            eager_gain += eager.gain(0) + eager.gain(3);
            widening += good.widening(0) + good.widening(3);
        }
        let (gain, widening) = (gain / (2 * n) as f64, widening / (2 * n) as f64);
        let eager_gain = eager_gain / (2 * n) as f64;
        assert!(gain < params.gain + 0.02, "mean gain {gain}");
        assert!(eager_gain > gain + 0.05, "{eager_gain} against {gain}");
        assert!(
            (widening - spread).abs() < 0.2,
            "mean widening {widening} against {spread}"
        );
        // Maps five tracker deviations off (a fall they have not seen): the observation wins and
        // is not gated as an outlier; the positions are judged apart from the angles.
        let mut off = Innovations::new(&noise, &params);
        for _ in 0..20 {
            off.update(&[0.005, -0.005, 0.005, 0.0, 0.0, 0.0]);
        }
        assert!(off.gain(0) > 0.93, "{}", off.gain(0));
        assert!((off.widening(1) - 5.0).abs() < 0.05, "{}", off.widening(1));
        assert_eq!(off.gain(4), params.gain);
        assert_eq!(off.widening(4), 1.0);
        // Weight 0: the fixed-gain filter, whatever the innovations.
        let mut fixed = Innovations::new(
            &noise,
            &FilterParams {
                innovation_weight: 0.0,
                ..params
            },
        );
        fixed.update(&[0.05; 6]);
        assert!((fixed.gain(0) - params.gain).abs() < 1e-12);
        assert!((fixed.widening(0) - spread).abs() < 1e-12);
    }

    #[test]
    fn a_fast_predicted_step_raises_the_gain_and_widens_the_gate_before_its_innovation() {
        let noise = NoiseLevel {
            position: 0.001,
            angle: 0.01,
        };
        let params = FilterParams::default();
        let mut f = Innovations::new(&noise, &params);
        // At rest the minimum gain, the gate at its start.
        f.expect_motion(&[0.0; 6]);
        assert_eq!(f.gain(0), params.gain);
        assert_eq!(f.gain(3), params.gain);
        let start = f.widening(3);
        // A fall predicted to turn the roll by 10° (17 angle deviations) and to move 6 mm along
        // x: the roll trusts the tracker, the other angles do not; the position's share is
        // spread over its three coordinates alike.
        f.expect_motion(&[0.006, 0.0, 0.0, 10f64.to_radians(), 0.0, 0.0]);
        assert!(f.gain(3) > 0.99, "{}", f.gain(3));
        assert!(f.widening(3) > 10.0 * start, "{}", f.widening(3));
        assert_eq!(f.gain(4), params.gain);
        assert_eq!(f.widening(5), start);
        assert_eq!(f.gain(0), f.gain(1));
        // P = β²·(6 mm)²/3 against R = (1 mm)²: S = P + R, a gain of 1 − m·R/S when that
        // beats the start.
        let p = (params.motion_error[0] * 0.006).powi(2) / 3.0;
        let expected = (1.0 - params.innovation_margin * 1e-6 / (p + 1e-6)).max(params.gain);
        assert!(expected > 0.5, "{expected}");
        assert!(
            (f.gain(0) - expected).abs() < 1e-9,
            "{} against {expected}",
            f.gain(0)
        );
        // Off: the innovations alone decide.
        let mut off = Innovations::new(
            &noise,
            &FilterParams {
                motion_error: [0.0; 2],
                ..params
            },
        );
        off.expect_motion(&[0.002, 0.0, 0.0, 10f64.to_radians(), 0.0, 0.0]);
        assert_eq!(off.gain(3), params.gain);
        assert_eq!(off.widening(3), start);
    }

    #[test]
    fn a_trial_starts_and_ends_smoothed_at_rest() {
        let sigma = 0.001;
        let noise = NoiseLevel {
            position: sigma,
            angle: sigma,
        };
        let params = FilterParams::default();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let jitter = Normal::new(0.0, sigma).unwrap();
        // At rest for 10 poses, pushed along x at 2 mm per step, at rest for the last 10.
        let truth: Vec<Pose> = (0..40)
            .map(|t| {
                [
                    0.002 * (t.clamp(10, 30) - 10) as f64,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                ]
            })
            .collect();
        let (mut first, mut last, mut raw) = (0.0, 0.0, 0.0);
        let runs = 50;
        for _ in 0..runs {
            let noisy: Vec<Pose> = truth
                .iter()
                .map(|p| {
                    let mut p = *p;
                    p[1] += jitter.sample(&mut rng);
                    p
                })
                .collect();
            let out = smooth_trial(&trial(noisy.clone()), &noise, &params);
            // The first motion o(0), which every rollout starts with, and the last, which the
            // maps of a resting object learn: both ~0 in truth.
            first += (out.steps[1].object[1] - out.steps[0].object[1]).abs();
            last += (out.steps[39].object[1] - out.steps[38].object[1]).abs();
            raw += (noisy[1][1] - noisy[0][1]).abs();
        }
        let (first, last, raw) = (first / runs as f64, last / runs as f64, raw / runs as f64);
        // Raw: |N(0, 2σ²)| ≈ 1.13σ; a shortened window leaves both poses raw.
        assert!(raw > 0.8 * sigma, "{raw}");
        assert!(first < 0.25 * sigma, "smoothed {first} against raw {raw}");
        assert!(last < 0.25 * sigma, "smoothed {last} against raw {raw}");
    }

    #[test]
    fn the_window_is_wide_on_a_steady_motion_and_narrow_at_a_fall() {
        let sigma = 0.001;
        let noise = NoiseLevel {
            position: sigma,
            angle: sigma,
        };
        let params = FilterParams::default();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let jitter = Normal::new(0.0, sigma).unwrap();
        let n = 45;
        // x slides at 2 mm per step; roll rests, falls with an acceleration of 0.3σ per step²
        // for 8 steps, and stops dead on the table.
        let truth: Vec<Pose> = (0..n)
            .map(|t| {
                let a = t.clamp(20, 28) as f64 - 20.0;
                [0.002 * t as f64, 0.0, 0.0, 0.5 * 3e-4 * a * a, 0.0, 0.0]
            })
            .collect();
        let noisy: Vec<Pose> = truth
            .iter()
            .map(|p| {
                let mut p = *p;
                p[0] += jitter.sample(&mut rng);
                p[3] += jitter.sample(&mut rng);
                p
            })
            .collect();
        let out = smooth_trial(&trial(noisy.clone()), &noise, &params);
        let chosen: Vec<Pose> = out.steps.iter().map(|s| s.object).collect();
        let column = |poses: &[Pose], k: usize| poses.iter().map(|p| p[k]).collect::<Vec<_>>();
        let error = |y: &[f64], k: usize, range: std::ops::Range<usize>| {
            range
                .clone()
                .map(|t| (y[t] - truth[t][k]).abs())
                .sum::<f64>()
                / range.len() as f64
        };
        // The slide: the chosen window beats the old fixed h = 4 (and the raw poses). By 20%
        // before both shared the shifted start window, which smooths h = 4's first poses too.
        let slide = error(&column(&chosen, 0), 0, 0..n);
        let h4 = error(&savitzky_golay(&column(&noisy, 0), 4), 0, 0..n);
        assert!(slide < 0.85 * h4, "chosen {slide} against h = 4 {h4}");
        // Around the stop a window as wide on the roll would blur the fall into the rest.
        let stop = 24..33;
        let fall = error(&column(&chosen, 3), 3, stop.clone());
        let wide = error(
            &savitzky_golay(&column(&noisy, 3), params.half_window),
            3,
            stop,
        );
        assert!(fall < 0.7 * wide, "chosen {fall} against h = 12 {wide}");
    }
}
