//! The per-sample formulas of RobustGNG as small pure functions (thesis §4.1.1.1–2):
//! inverse errors and their harmonic means (Eqs. 9–10), the learning-quality function
//! (Eq. 11), the outlier-restricting distances (Eqs. 13–15) and the position of an inserted
//! node (Eqs. 17–18).
//!
//! Readings where the thesis is loose:
//! - "log" in Eq. 11 is the natural logarithm (the thresholds 0.1 and 1 are unitless).
//! - The 10⁻² the thesis adds to Euclidean distances (`offset`) is added to every distance
//!   that is inverted or compared with a restricting distance (Eqs. 9, 13, 14, 15). The step
//!   of Eq. 12 in the "closer than the restricting distance" case uses the raw distance, so a
//!   node never overshoots the sample.
//! - Eq. 17 takes component-wise harmonic means of *signed* differences, which is undefined
//!   for mixed signs and explodes for near-zero components. [`insertion_offset`] takes the
//!   harmonic mean of the *magnitudes*, each floored at `offset`, and gives component k the
//!   sign of the arithmetic mean of the signed differences (the side the errors lie on on
//!   average). With uniform signs and components above the floor this is exactly Eq. 17.
//!   The window is an exponential one of effective length θ+1 (a running mean for the first
//!   θ+1 wins): a ring of θ+1 vectors per node would make a 500-node, 18-D quantizer carry
//!   ~0.5 million numbers in its serialised form for a quantity used only at insertions.

/// Eq. 9 with the offset: the inverse error of a sample at Euclidean distance `dist`.
pub fn inverse_error(dist: f64, offset: f64) -> f64 {
    1.0 / (dist + offset)
}

/// Eq. 10: the harmonic mean error of a window, from the sum of its inverse errors.
/// An empty window has mean error 0 (a node that has not won yet is not a candidate for
/// insertion, Algorithm 2 step 7: `e_r = e_q = e_f = 0`).
pub fn harmonic_mean_error(sum_inverse: f64, count: usize) -> f64 {
    if count == 0 || sum_inverse <= 0.0 {
        0.0
    } else {
        count as f64 / sum_inverse
    }
}

/// The learning-quality measure −(log⟨e(t)⟩ − log⟨e(t−τ)⟩): positive when the node's mean
/// error has decreased. Without a previous window (a fresh node) the quality is +∞: a new
/// node learns at the full default rate.
pub fn learning_quality(mean_now: f64, mean_before: Option<f64>) -> f64 {
    match mean_before {
        Some(b) if b > 0.0 && mean_now > 0.0 => -(mean_now.ln() - b.ln()),
        _ => f64::INFINITY,
    }
}

/// Eq. 11 as the factor applied to the default rate η_k: 1 above quality 1, the quality
/// itself between 0.1 and 1, 0.1 otherwise (continuous at both thresholds).
pub fn rate_factor(quality: f64) -> f64 {
    if quality > 1.0 {
        1.0
    } else if quality > 0.1 {
        quality
    } else {
        0.1
    }
}

/// Eq. 14: the winner's new restricting distance from the previous one and the (offset)
/// distance `delta` of the current sample: a harmonic mean when the sample is farther away
/// (so outliers pull it up only slowly), an arithmetic mean when it is closer.
pub fn restricting_update(d_prev: f64, delta: f64) -> f64 {
    if delta >= d_prev {
        1.0 / (0.5 * (1.0 / d_prev + 1.0 / delta))
    } else {
        0.5 * (d_prev + delta)
    }
}

/// Eq. 13: the step length factor σ_k. `d_prev` is d_k(t−1), `d_now` is d_k(t) (equal to
/// `d_prev` for a node that is not the winner), `delta` the offset distance and `raw` the
/// Euclidean distance of the sample.
pub fn restricted_step(d_prev: f64, d_now: f64, delta: f64, raw: f64) -> f64 {
    if delta >= d_prev { d_now } else { raw }
}

/// Eq. 15: the initial restricting distance of a node at `w`: the harmonic mean of the
/// (offset) distances from all data points. `data` is row-major with `w.len()` columns.
pub fn initial_restricting_distance(data: &[f64], w: &[f64], offset: f64) -> f64 {
    fn run<const N: usize>(data: &[f64], w: &[f64], offset: f64) -> (f64, usize) {
        let w: &[f64; N] = w.try_into().expect("N = w.len()");
        let mut sum = 0.0;
        let mut n = 0;
        for x in data.chunks_exact(N) {
            let mut d = 0.0;
            for k in 0..N {
                let t = x[k] - w[k];
                d += t * t;
            }
            sum += inverse_error(d.sqrt(), offset);
            n += 1;
        }
        (sum, n)
    }
    let dim = w.len();
    let (sum, n) = match dim {
        2 => run::<2>(data, w, offset),
        6 => run::<6>(data, w, offset),
        18 => run::<18>(data, w, offset),
        _ => {
            let mut sum = 0.0;
            let mut n = 0usize;
            for x in data.chunks_exact(dim) {
                sum += inverse_error(dist(x, w), offset);
                n += 1;
            }
            (sum, n)
        }
    };
    harmonic_mean_error(sum, n)
}

/// Eq. 17 guarded (see the module comment), times the factor 2 of Eq. 18: the offset from
/// the parent q to the inserted node. `mean_inv_abs[k]` is the window mean of
/// 1/max(|x_k − w_k|, offset), `mean_signed[k]` the window mean of x_k − w_k.
pub fn insertion_offset(mean_inv_abs: &[f64], mean_signed: &[f64], out: &mut [f64]) {
    for k in 0..out.len() {
        let magnitude = if mean_inv_abs[k] > 0.0 {
            1.0 / mean_inv_abs[k]
        } else {
            0.0
        };
        let sign = if mean_signed[k] < 0.0 { -1.0 } else { 1.0 };
        out[k] = 2.0 * sign * magnitude;
    }
}

/// Euclidean distance.
pub fn dist(a: &[f64], b: &[f64]) -> f64 {
    sq_dist(a, b).sqrt()
}

/// Squared Euclidean distance.
#[inline]
pub fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        let d = x - y;
        s += d * d;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn learning_quality_at_and_between_thresholds() {
        // Error fell from e² to 1: quality 2 > 1, full rate.
        let q = learning_quality(1.0, Some(std::f64::consts::E.powi(2)));
        assert!(close(q, 2.0));
        assert_eq!(rate_factor(q), 1.0);
        // Exactly at the upper threshold: quality 1 is not > 1, so the rate is 1·η.
        let q = learning_quality(1.0, Some(std::f64::consts::E));
        assert!(close(q, 1.0));
        assert!(close(rate_factor(q), 1.0));
        // Between the thresholds the quality itself scales η: error fell by e^0.5.
        let q = learning_quality(2.0, Some(2.0 * 0.5f64.exp()));
        assert!(close(q, 0.5));
        assert!(close(rate_factor(q), 0.5));
        // At the lower threshold and below (error unchanged or rising): 0.1·η.
        assert!(close(rate_factor(0.1), 0.1));
        let q = learning_quality(3.0, Some(3.0));
        assert_eq!(q, 0.0);
        assert_eq!(rate_factor(q), 0.1);
        assert_eq!(rate_factor(learning_quality(4.0, Some(2.0))), 0.1);
        // A node without a previous window learns at the full rate.
        assert_eq!(rate_factor(learning_quality(1.0, None)), 1.0);
    }

    #[test]
    fn harmonic_means() {
        // Distances 1, 2, 4 → inverse errors 1, 0.5, 0.25 → mean error 3 / 1.75.
        let s = inverse_error(1.0, 0.0) + inverse_error(2.0, 0.0) + inverse_error(4.0, 0.0);
        assert!(close(harmonic_mean_error(s, 3), 3.0 / 1.75));
        assert_eq!(harmonic_mean_error(0.0, 0), 0.0);
        assert!(close(inverse_error(0.0, 0.01), 100.0));
    }

    #[test]
    fn restricting_distance_updates() {
        // Farther sample: harmonic mean of 1 and 3 = 1 / (0.5·(1 + 1/3)) = 1.5.
        assert!(close(restricting_update(1.0, 3.0), 1.5));
        // Closer sample: arithmetic mean of 1 and 0.5 = 0.75.
        assert!(close(restricting_update(1.0, 0.5), 0.75));
        // Equal: both branches agree.
        assert!(close(restricting_update(2.0, 2.0), 2.0));
        // An outlier at distance 100 moves d only to ~2 and the step is capped by it.
        let d = restricting_update(1.0, 100.0);
        assert!(close(d, 2.0 / 1.01));
        assert!(close(restricted_step(1.0, d, 100.0, 99.99), d));
        // A close sample steps by its raw distance.
        assert!(close(restricted_step(1.0, 0.75, 0.5, 0.49), 0.49));
    }

    #[test]
    fn initial_restricting_distance_is_a_harmonic_mean() {
        // Points at distances 1 and 3 from the origin (offset 0): 2 / (1 + 1/3) = 1.5.
        let data = [1.0, 0.0, 0.0, 3.0];
        assert!(close(
            initial_restricting_distance(&data, &[0.0, 0.0], 0.0),
            1.5
        ));
        // With the offset: distances 1.5 and 3.5.
        let d = initial_restricting_distance(&data, &[0.0, 0.0], 0.5);
        assert!(close(d, 2.0 / (1.0 / 1.5 + 1.0 / 3.5)));
    }

    #[test]
    fn insertion_offset_guards_mixed_signs() {
        // Same signs: differences (0.5, −0.25) and (0.25, −0.25) → harmonic means
        // 2 / (2 + 4) = 1/3 and 0.25, with their signs, doubled.
        let inv = [(2.0 + 4.0) / 2.0, (4.0 + 4.0) / 2.0];
        let signed = [(0.5 + 0.25) / 2.0, -0.25];
        let mut out = [0.0; 2];
        insertion_offset(&inv, &signed, &mut out);
        assert!(close(out[0], 2.0 / 3.0) && close(out[1], -0.5));
        // Mixed signs in component 0 (+1, −0.5): magnitude from |·|, sign of the mean (+).
        let inv = [(1.0 + 2.0) / 2.0];
        let signed = [(1.0 - 0.5) / 2.0];
        let mut out = [0.0];
        insertion_offset(&inv, &signed, &mut out);
        assert!(close(out[0], 2.0 * 2.0 / 3.0));
        assert!(out[0].is_finite());
    }
}
