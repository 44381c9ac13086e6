//! Description lengths (thesis §4.1.1.3–4, Eqs. 19–22) and the dislocated-node test (Eq. 21).
//!
//! `MDL = modelL + errorL`, `errorL = κ Σ_i Σ_{x∈S_i} Σ_k max(log2(|x_k − w_ik| / ε), 1)`,
//! `modelL = K·M + N·log2 M`, `K = d·⌈log2(ν/ε)⌉`. S_i is the Voronoi set of node i
//! (Euclidean nearest prototype).
//!
//! Readings: ν, "the average value in the data set minus its lower limit", is taken per
//! dimension (mean_k − min_k) and averaged over the dimensions. K, "the number of bits needed
//! to encode a single data vector", is d components of ⌈log2(ν/ε)⌉ bits each, as errorL also
//! counts its bits per component: a prototype is a vector of d numbers and costs what d numbers
//! cost. Read as one component's bits (the formula without d), a node in 18-D costs ~10 bits
//! while it saves ~100 bits of errorL on any single point it sits on, and the input quantizers
//! of the robot grow one node per two points (measured: ~280 nodes for ~500 points per region,
//! 8 s per trial to warm-start). With d·K they keep tens of nodes, and on the 2-D synthetic
//! sets both readings give the same cluster counts (measured on all nine distributions).
//! K is at least 1 bit per component (a data set narrower than ε would otherwise get a
//! non-positive cost per node). A zero difference costs the floor of 1 bit (log2 0 = −∞ under
//! the max).
use super::Points;
use super::formulas::sq_dist;

/// K of Eq. 20: the bits to encode one data vector, d·⌈log2(ν/ε)⌉ (see the module docs).
pub fn vector_bits(data: &Points, epsilon: f64) -> f64 {
    let n = data.len();
    if n == 0 {
        return 1.0;
    }
    let dim = data.dim();
    let mut sum = vec![0.0; dim];
    let mut lo = vec![f64::INFINITY; dim];
    for x in data.rows() {
        for k in 0..dim {
            sum[k] += x[k];
            lo[k] = lo[k].min(x[k]);
        }
    }
    let nu = (0..dim).map(|k| sum[k] / n as f64 - lo[k]).sum::<f64>() / dim as f64;
    let k = (nu / epsilon).log2().ceil();
    dim as f64 * if k.is_finite() { k.max(1.0) } else { 1.0 }
}

/// The bits of one component difference: max(log2(|diff|/ε), 1).
#[inline]
pub fn component_bits(diff: f64, epsilon: f64) -> f64 {
    let a = diff.abs();
    if a <= epsilon * 2.0 {
        // log2(a/ε) ≤ 1 here (and −∞ at 0): the floor applies.
        1.0
    } else {
        (a / epsilon).log2()
    }
}

/// The (unweighted) bits of a point against its prototype: Σ_k max(log2(|x_k−w_k|/ε), 1).
/// Computed as log2 of a product (one logarithm per 16 components instead of one each):
/// max(log2 r, 1) = log2 max(r, 2).
#[inline]
pub fn point_bits(x: &[f64], w: &[f64], epsilon: f64) -> f64 {
    let inv = 1.0 / epsilon;
    let mut bits = 0.0;
    for (xc, wc) in x.chunks(16).zip(w.chunks(16)) {
        let mut prod = 1.0;
        for (a, b) in xc.iter().zip(wc) {
            prod *= ((a - b).abs() * inv).max(2.0);
        }
        bits += prod.log2();
    }
    bits
}

/// modelL of Eq. 20 for M nodes and N points.
pub fn model_length(k_bits: f64, m: usize, n: usize) -> f64 {
    if m == 0 {
        return 0.0;
    }
    k_bits * m as f64 + n as f64 * (m as f64).log2()
}

/// Nearest prototype (lowest index on ties) and its squared distance, specialised for
/// the dimensions the project uses (2-D synthetic data, 6-D outputs, 18-D inputs).
#[inline]
pub fn nearest(w: &[f64], dim: usize, x: &[f64]) -> (usize, f64) {
    match dim {
        2 => nearest_n::<2>(w, x),
        6 => nearest_n::<6>(w, x),
        18 => nearest_n::<18>(w, x),
        _ => {
            let mut best = 0;
            let mut bd = f64::INFINITY;
            for (i, p) in w.chunks_exact(dim).enumerate() {
                let d = sq_dist(x, p);
                if d < bd {
                    bd = d;
                    best = i;
                }
            }
            (best, bd)
        }
    }
}

#[inline]
fn nearest_n<const N: usize>(w: &[f64], x: &[f64]) -> (usize, f64) {
    let x: &[f64; N] = x.try_into().expect("dimension checked by the caller");
    let mut best = 0;
    let mut bd = f64::INFINITY;
    for (i, p) in w.chunks_exact(N).enumerate() {
        let p: &[f64; N] = p.try_into().expect("chunks of N");
        let mut d = 0.0;
        for k in 0..N {
            let t = x[k] - p[k];
            d += t * t;
        }
        if d < bd {
            bd = d;
            best = i;
        }
    }
    (best, bd)
}

/// Index of the nearest and the second-nearest prototype (second = `usize::MAX` when there
/// is only one) with their squared distances. `w` is row-major with `dim` columns.
#[inline]
pub fn two_nearest(w: &[f64], dim: usize, x: &[f64]) -> (usize, f64, usize, f64) {
    match dim {
        2 => two_nearest_n::<2>(w, x),
        6 => two_nearest_n::<6>(w, x),
        18 => two_nearest_n::<18>(w, x),
        _ => two_nearest_dyn(w, dim, x),
    }
}

fn two_nearest_dyn(w: &[f64], dim: usize, x: &[f64]) -> (usize, f64, usize, f64) {
    let (mut b1, mut d1, mut b2, mut d2) = (usize::MAX, f64::INFINITY, usize::MAX, f64::INFINITY);
    for (i, p) in w.chunks_exact(dim).enumerate() {
        let d = sq_dist(x, p);
        if d < d1 {
            b2 = b1;
            d2 = d1;
            b1 = i;
            d1 = d;
        } else if d < d2 {
            b2 = i;
            d2 = d;
        }
    }
    (b1, d1, b2, d2)
}

#[inline]
fn two_nearest_n<const N: usize>(w: &[f64], x: &[f64]) -> (usize, f64, usize, f64) {
    let x: &[f64; N] = x.try_into().expect("dimension checked by the caller");
    let (mut b1, mut d1, mut b2, mut d2) = (usize::MAX, f64::INFINITY, usize::MAX, f64::INFINITY);
    for (i, p) in w.chunks_exact(N).enumerate() {
        let p: &[f64; N] = p.try_into().expect("chunks of N");
        let mut d = 0.0;
        for k in 0..N {
            let t = x[k] - p[k];
            d += t * t;
        }
        if d < d2 {
            if d < d1 {
                b2 = b1;
                d2 = d1;
                b1 = i;
                d1 = d;
            } else {
                b2 = i;
                d2 = d;
            }
        }
    }
    (b1, d1, b2, d2)
}

/// errorL of Eq. 20 (already multiplied by κ).
pub fn error_length(data: &Points, w: &[f64], kappa: f64, epsilon: f64) -> f64 {
    let dim = data.dim();
    let mut bits = 0.0;
    for x in data.rows() {
        let (i, _) = nearest(w, dim, x);
        bits += point_bits(x, &w[i * dim..(i + 1) * dim], epsilon);
    }
    kappa * bits
}

/// MDL of Eq. 19 for prototypes `w` (row-major, `data.dim()` columns).
pub fn mdl(data: &Points, w: &[f64], kappa: f64, epsilon: f64) -> f64 {
    let m = w.len() / data.dim();
    model_length(vector_bits(data, epsilon), m, data.len()) + error_length(data, w, kappa, epsilon)
}

/// ΔMDL of Eq. 21 for removing each node in turn: `−K + N(log2(M−1) − log2 M) + κ·(the
/// extra error bits of f's points, re-assigned to their second-nearest prototype)`.
/// Negative means the node is dislocated. Needs M ≥ 2 (with one node nothing is removable:
/// the result is `[+∞]`).
pub fn dislocation_deltas(data: &Points, w: &[f64], kappa: f64, epsilon: f64) -> Vec<f64> {
    let dim = data.dim();
    let m = w.len() / dim;
    if m < 2 {
        return vec![f64::INFINITY; m];
    }
    let mut extra = vec![0.0; m];
    let cols = super::columns::Columns::from_rows(w, dim);
    for x in data.rows() {
        let (i, _, j, _) = cols.two_nearest(x);
        let own = point_bits(x, &w[i * dim..(i + 1) * dim], epsilon);
        let other = point_bits(x, &w[j * dim..(j + 1) * dim], epsilon);
        extra[i] += other - own;
    }
    let k = vector_bits(data, epsilon);
    let n = data.len() as f64;
    let model_delta = -k + n * (((m - 1) as f64).log2() - (m as f64).log2());
    extra.iter().map(|e| model_delta + kappa * e).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mdl_of_a_tiny_case_by_hand() {
        // Two points in 1-D, ε = 0.25: values 0 and 1, mean 0.5, min 0 → ν = 0.5,
        // K = ⌈log2(0.5/0.25)⌉ = 1.
        let data = Points::new(1, vec![0.0, 1.0]).unwrap();
        assert_eq!(vector_bits(&data, 0.25), 1.0);
        // One prototype at 0.25: |0−0.25|/ε = 1 → max(0,1) = 1 bit; |1−0.25|/ε = 3 →
        // log2 3 bits. modelL = 1·1 + 2·log2 1 = 1.
        let w = [0.25];
        let err = 1.0 + 3f64.log2();
        assert!((error_length(&data, &w, 1.0, 0.25) - err).abs() < 1e-12);
        assert!((mdl(&data, &w, 1.0, 0.25) - (1.0 + err)).abs() < 1e-12);
        // κ = 2 doubles the error part only.
        assert!((mdl(&data, &w, 2.0, 0.25) - (1.0 + 2.0 * err)).abs() < 1e-12);
        // Two prototypes on the points: errorL = 2·1 bit (floor), modelL = 2·1 + 2·1 = 4.
        assert!((mdl(&data, &[0.0, 1.0], 1.0, 0.25) - 6.0).abs() < 1e-12);
        // K never drops below one bit per component.
        assert_eq!(
            vector_bits(&Points::new(1, vec![3.0, 3.0]).unwrap(), 1e-4),
            1.0
        );
        assert_eq!(
            vector_bits(&Points::new(3, vec![3.0, 3.0, 3.0]).unwrap(), 1e-4),
            3.0
        );
        // d components of ⌈log2(ν/ε)⌉ bits: ν = 0.5 in both dimensions, ε = 0.25 → 2 · 1.
        let data2 = Points::new(2, vec![0.0, 0.0, 1.0, 1.0]).unwrap();
        assert_eq!(vector_bits(&data2, 0.25), 2.0);
    }

    #[test]
    fn component_bits_floor() {
        assert_eq!(component_bits(0.0, 1e-4), 1.0);
        assert_eq!(component_bits(1e-4, 1e-4), 1.0);
        assert!((component_bits(-8e-4, 1e-4) - 3.0).abs() < 1e-12);
    }

    #[test]
    fn dislocated_node_on_a_crafted_case() {
        // 1-D, ε = 0.01: 20 points near 0 and 20 near 10; prototypes at 0 and 10 and a
        // third at 5.2 that owns only one point at 5.0. Removing that third node costs the
        // point a few bits but saves K + N·log2(3/2) bits: it is dislocated, the others
        // are not.
        let mut v = Vec::new();
        for i in 0..20 {
            v.push(i as f64 * 0.01);
            v.push(10.0 + i as f64 * 0.01);
        }
        v.push(5.0);
        let data = Points::new(1, v).unwrap();
        let w = [0.1, 10.1, 5.2];
        let d = dislocation_deltas(&data, &w, 1.0, 0.01);
        assert!(d[0] > 0.0 && d[1] > 0.0, "{d:?}");
        assert!(d[2] < 0.0, "{d:?}");
        // By hand: K = ⌈log2(ν/ε)⌉ with ν = mean − min = 205.1/41 = 5.0024…, so K = 9.
        assert_eq!(vector_bits(&data, 0.01), 9.0);
        // The point at 5.0 goes from |5−5.2| = 0.2 (log2 20 bits) to |5−0.1| = 4.9
        // (log2 490 bits); N = 41, M = 3.
        let expected = -9.0 + 41.0 * (2f64.log2() - 3f64.log2()) + (490f64.log2() - 20f64.log2());
        assert!((d[2] - expected).abs() < 1e-9, "{} vs {expected}", d[2]);
    }
}
