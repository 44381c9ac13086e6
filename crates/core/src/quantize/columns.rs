//! Column-major (structure-of-arrays) copies of row-major vectors, and the distance kernels
//! that scan them: the winner search of Algorithm 2 (nearest and second-nearest prototype,
//! also used by Eq. 21's re-assignment) and Eq. 15's harmonic mean of the (offset)
//! distances from the data points to a node.
//!
//! Why columns: a squared distance must be summed component by component in the order
//! k = 0, 1, …, d−1 to give exactly the value of the row-major scan (floating-point addition
//! is not associative), so a distance cannot be split across SIMD lanes. Laid out by column,
//! eight vectors' distances are summed side by side, lane l adding the same terms in the
//! same order as the scalar loop would for vector l: the results are bit-identical to the
//! row-major scalar code, only computed several at a time. No fused multiply–add is used
//! (Rust never contracts `a * b + c`), so the AVX-512F and AVX2 builds of a kernel and the
//! portable one agree to the last bit too. A block of [`LANES`] is one AVX-512 register:
//! where the CPU has AVX-512F that build runs (4–6% less CPU in the quantizers' fits than
//! AVX2's on `bench learning --physics varied`, the same quantizers).
use super::formulas::inverse_error;

/// Vectors per block: one AVX-512 register or two AVX2 ones.
pub(super) const LANES: usize = 8;

/// `len` vectors of dimension `dim`, stored by column: component k of vector i at
/// `data[k * stride + i]`. `stride` is a multiple of [`LANES`] and at least `len`; the
/// padding slots hold 0 and are never reported.
#[derive(Clone, Debug, Default)]
pub(super) struct Columns {
    pub(super) dim: usize,
    pub(super) len: usize,
    pub(super) stride: usize,
    pub(super) data: Vec<f64>,
}

impl Columns {
    /// The column-major copy of row-major `rows` (`dim` components each).
    pub(super) fn from_rows(rows: &[f64], dim: usize) -> Columns {
        let mut c = Columns {
            dim,
            ..Columns::default()
        };
        c.assign(rows, dim);
        c
    }

    /// Overwrite with row-major `rows`, keeping the allocation when it is large enough.
    pub(super) fn assign(&mut self, rows: &[f64], dim: usize) {
        let len = rows.len() / dim;
        let stride = len.next_multiple_of(LANES).max(LANES);
        self.dim = dim;
        self.len = len;
        self.stride = stride;
        self.data.clear();
        self.data.resize(dim * stride, 0.0);
        for (i, row) in rows.chunks_exact(dim).enumerate() {
            for (k, &v) in row.iter().enumerate() {
                self.data[k * stride + i] = v;
            }
        }
    }

    /// Overwrite vector `i` (`i < len`).
    #[inline]
    pub(super) fn set(&mut self, i: usize, row: &[f64]) {
        debug_assert!(i < self.len && row.len() == self.dim);
        for (k, &v) in row.iter().enumerate() {
            self.data[k * self.stride + i] = v;
        }
    }

    /// Append a vector, growing the stride (a re-layout) when it is full.
    pub(super) fn push(&mut self, row: &[f64]) {
        if self.len == self.stride {
            let stride = (2 * self.stride).max(LANES);
            let mut data = vec![0.0; self.dim * stride];
            for k in 0..self.dim {
                data[k * stride..k * stride + self.len]
                    .copy_from_slice(&self.data[k * self.stride..k * self.stride + self.len]);
            }
            self.data = data;
            self.stride = stride;
        }
        self.len += 1;
        self.set(self.len - 1, row);
    }

    /// Remove vector `i`; the last one takes its index (as `Vec::swap_remove`).
    pub(super) fn swap_remove(&mut self, i: usize) {
        let last = self.len - 1;
        for k in 0..self.dim {
            let col = &mut self.data[k * self.stride..(k + 1) * self.stride];
            col[i] = col[last];
            col[last] = 0.0;
        }
        self.len = last;
    }

    /// Index of the nearest and the second-nearest vector to `x` (second = `usize::MAX`
    /// when there is only one) with their squared distances: exactly what
    /// `mdl::two_nearest` returns on the row-major copy, ties to the lower index.
    #[inline]
    pub(super) fn two_nearest(&self, x: &[f64]) -> (usize, f64, usize, f64) {
        debug_assert_eq!(x.len(), self.dim);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked just above).
            return unsafe { two_nearest_avx512(self, x) };
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { two_nearest_avx2(self, x) };
        }
        two_nearest_body(self, x)
    }

    /// [`Columns::two_nearest`] with a guess: `hints` (any indices; those ≥ `len` are
    /// ignored) are measured first, so that the scan knows a small second-nearest distance
    /// from the start and can skip, every [`SEGMENT`] components, a block of vectors whose
    /// partial sums all exceed it. A partial sum of squares never decreases as terms are
    /// added (rounding is monotone), so a skipped vector's full distance exceeds the final
    /// second-nearest one: the answer is exact, ties to the lower index as without hints.
    #[inline]
    pub(super) fn two_nearest_hinted(
        &self,
        x: &[f64],
        hints: [usize; 2],
    ) -> (usize, f64, usize, f64) {
        debug_assert_eq!(x.len(), self.dim);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked just above).
            return unsafe { two_nearest_hinted_avx512(self, x, hints) };
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { two_nearest_hinted_avx2(self, x, hints) };
        }
        two_nearest_hinted_body(self, x, hints)
    }

    /// Index of the nearest vector to `x` and its squared distance: exactly what
    /// `mdl::nearest` returns on the row-major copy, ties to the lower index, (0, +∞) when no
    /// distance is finite. A block of vectors whose partial sums all exceed the nearest
    /// distance so far is skipped every [`SEGMENT`] components, as in
    /// [`Columns::two_nearest_hinted`]. Prediction's nearest-node search (one per input and
    /// output quantizer and step of a rollout) takes this path.
    #[inline]
    pub(super) fn nearest(&self, x: &[f64]) -> (usize, f64) {
        debug_assert_eq!(x.len(), self.dim);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked just above).
            return unsafe { nearest_avx512(self, x) };
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { nearest_avx2(self, x) };
        }
        nearest_body(self, x)
    }

    /// Eq. 15 with the offset, for a node at `w`: the harmonic mean of the offset distances
    /// from every vector of this set, summed in index order as
    /// `formulas::initial_restricting_distance` sums them on the row-major copy.
    #[inline]
    pub(super) fn harmonic_mean_distance(&self, w: &[f64], offset: f64) -> f64 {
        debug_assert_eq!(w.len(), self.dim);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked just above).
            return unsafe { harmonic_mean_distance_avx512(self, w, offset) };
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { harmonic_mean_distance_avx2(self, w, offset) };
        }
        harmonic_mean_distance_body(self, w, offset)
    }
}

/// Squared distances from `x` to the block of vectors starting at `i0`, each summed over
/// k = 0..d in order (the padding lanes give garbage-free but meaningless values).
#[inline(always)]
fn block_sq_dists(c: &Columns, x: &[f64], i0: usize) -> [f64; LANES] {
    let mut acc = [0.0f64; LANES];
    for (k, &xk) in x.iter().enumerate() {
        let col: &[f64; LANES] = c.data[k * c.stride + i0..k * c.stride + i0 + LANES]
            .try_into()
            .expect("a block of LANES");
        for l in 0..LANES {
            let t = xk - col[l];
            acc[l] += t * t;
        }
    }
    acc
}

#[inline(always)]
fn two_nearest_body(c: &Columns, x: &[f64]) -> (usize, f64, usize, f64) {
    let (mut b1, mut d1, mut b2, mut d2) = (usize::MAX, f64::INFINITY, usize::MAX, f64::INFINITY);
    let mut i0 = 0;
    while i0 < c.len {
        let acc = block_sq_dists(c, x, i0);
        let valid = (c.len - i0).min(LANES);
        for (l, &d) in acc.iter().enumerate().take(valid) {
            if d < d2 {
                if d < d1 {
                    b2 = b1;
                    d2 = d1;
                    b1 = i0 + l;
                    d1 = d;
                } else {
                    b2 = i0 + l;
                    d2 = d;
                }
            }
        }
        i0 += LANES;
    }
    (b1, d1, b2, d2)
}

/// Components summed between two pruning tests of [`Columns::two_nearest_hinted`].
pub(super) const SEGMENT: usize = 3;

/// The two smallest (distance, index) pairs seen, ordered lexicographically: the same pair
/// a scan in index order with strict comparisons keeps (an infinite or NaN distance never
/// enters, as there).
struct Top2 {
    b1: usize,
    d1: f64,
    b2: usize,
    d2: f64,
}

impl Top2 {
    #[inline(always)]
    fn offer(&mut self, i: usize, d: f64) {
        // NaN and +∞ (an overflowed distance) are never offered, as in the row-major scan.
        if d.is_nan() || d == f64::INFINITY {
            return;
        }
        if d < self.d1 || (d == self.d1 && i < self.b1) {
            self.b2 = self.b1;
            self.d2 = self.d1;
            self.b1 = i;
            self.d1 = d;
        } else if d < self.d2 || (d == self.d2 && i < self.b2) {
            self.b2 = i;
            self.d2 = d;
        }
    }
}

#[inline(always)]
fn two_nearest_hinted_body(c: &Columns, x: &[f64], hints: [usize; 2]) -> (usize, f64, usize, f64) {
    // A known dimension unrolls the segments; the others take the general loop.
    match c.dim {
        2 => hinted::<2>(c, x, hints),
        6 => hinted::<6>(c, x, hints),
        18 => hinted::<18>(c, x, hints),
        _ => hinted_dyn(c, x, hints),
    }
}

#[inline(always)]
fn start_top2(c: &Columns, x: &[f64], hints: [usize; 2]) -> (Top2, usize, usize) {
    let mut top = Top2 {
        b1: usize::MAX,
        d1: f64::INFINITY,
        b2: usize::MAX,
        d2: f64::INFINITY,
    };
    let h0 = if hints[0] < c.len {
        hints[0]
    } else {
        usize::MAX
    };
    let h1 = if hints[1] < c.len && hints[1] != h0 {
        hints[1]
    } else {
        usize::MAX
    };
    for h in [h0, h1] {
        if h != usize::MAX {
            let mut d = 0.0;
            for (k, &xk) in x.iter().enumerate() {
                let t = xk - c.data[k * c.stride + h];
                d += t * t;
            }
            top.offer(h, d);
        }
    }
    (top, h0, h1)
}

#[inline(always)]
fn finish_block(top: &mut Top2, c: &Columns, acc: &[f64; LANES], i0: usize, h: (usize, usize)) {
    let valid = (c.len - i0).min(LANES);
    for (l, &d) in acc.iter().enumerate().take(valid) {
        let i = i0 + l;
        if i != h.0 && i != h.1 {
            top.offer(i, d);
        }
    }
}

#[inline(always)]
fn all_beyond(acc: &[f64; LANES], bound: f64) -> bool {
    let mut all = true;
    for &a in acc {
        all &= a > bound;
    }
    all
}

#[inline(always)]
fn hinted<const D: usize>(c: &Columns, x: &[f64], hints: [usize; 2]) -> (usize, f64, usize, f64) {
    let x: &[f64; D] = x.try_into().expect("dimension D");
    let (mut top, h0, h1) = start_top2(c, x, hints);
    let mut i0 = 0;
    while i0 < c.len {
        if let Some(acc) = pruned_block::<D>(c, x, i0, top.d2) {
            finish_block(&mut top, c, &acc, i0, (h0, h1));
        }
        i0 += LANES;
    }
    (top.b1, top.d1, top.b2, top.d2)
}

/// The squared distances from `x` to the block of vectors at `i0`, summed over k = 0..D in
/// order; `None` once, at a [`SEGMENT`] boundary, every partial sum exceeds `bound` (the block
/// holds no vector nearer than it).
#[inline(always)]
fn pruned_block<const D: usize>(
    c: &Columns,
    x: &[f64; D],
    i0: usize,
    bound: f64,
) -> Option<[f64; LANES]> {
    let s = c.stride;
    let data = &c.data[..D * s];
    let mut acc = [0.0f64; LANES];
    let mut k = 0;
    while k < D {
        let col: &[f64; LANES] = data[k * s + i0..k * s + i0 + LANES]
            .try_into()
            .expect("a block of LANES");
        for l in 0..LANES {
            let t = x[k] - col[l];
            acc[l] += t * t;
        }
        k += 1;
        if k % SEGMENT == 0 && k < D && all_beyond(&acc, bound) {
            return None;
        }
    }
    Some(acc)
}

fn hinted_dyn(c: &Columns, x: &[f64], hints: [usize; 2]) -> (usize, f64, usize, f64) {
    let (mut top, h0, h1) = start_top2(c, x, hints);
    let mut i0 = 0;
    'blocks: while i0 < c.len {
        let mut acc = [0.0f64; LANES];
        for (k, &xk) in x.iter().enumerate() {
            let col: &[f64; LANES] = c.data[k * c.stride + i0..k * c.stride + i0 + LANES]
                .try_into()
                .expect("a block of LANES");
            for l in 0..LANES {
                let t = xk - col[l];
                acc[l] += t * t;
            }
            if (k + 1) % SEGMENT == 0 && k + 1 < c.dim && all_beyond(&acc, top.d2) {
                i0 += LANES;
                continue 'blocks;
            }
        }
        finish_block(&mut top, c, &acc, i0, (h0, h1));
        i0 += LANES;
    }
    (top.b1, top.d1, top.b2, top.d2)
}

#[inline(always)]
fn nearest_body(c: &Columns, x: &[f64]) -> (usize, f64) {
    match c.dim {
        2 => nearest_d::<2>(c, x),
        6 => nearest_d::<6>(c, x),
        18 => nearest_d::<18>(c, x),
        _ => nearest_dyn(c, x),
    }
}

/// The nearest of the block's valid lanes, kept only when strictly nearer (NaN never is): in
/// index order, as the row-major scan keeps it.
#[inline(always)]
fn offer_nearest(best: &mut (usize, f64), c: &Columns, acc: &[f64; LANES], i0: usize) {
    for (l, &d) in acc.iter().enumerate().take((c.len - i0).min(LANES)) {
        if d < best.1 {
            *best = (i0 + l, d);
        }
    }
}

#[inline(always)]
fn nearest_d<const D: usize>(c: &Columns, x: &[f64]) -> (usize, f64) {
    let x: &[f64; D] = x.try_into().expect("dimension D");
    let mut best = (0, f64::INFINITY);
    let mut i0 = 0;
    while i0 < c.len {
        if let Some(acc) = pruned_block::<D>(c, x, i0, best.1) {
            offer_nearest(&mut best, c, &acc, i0);
        }
        i0 += LANES;
    }
    best
}

fn nearest_dyn(c: &Columns, x: &[f64]) -> (usize, f64) {
    let mut best = (0, f64::INFINITY);
    let mut i0 = 0;
    while i0 < c.len {
        offer_nearest(&mut best, c, &block_sq_dists(c, x, i0), i0);
        i0 += LANES;
    }
    best
}

#[inline(always)]
fn harmonic_mean_distance_body(c: &Columns, w: &[f64], offset: f64) -> f64 {
    let mut sum = 0.0;
    let mut j0 = 0;
    while j0 < c.len {
        let mut acc = [0.0f64; LANES];
        for (k, &wk) in w.iter().enumerate() {
            let col: &[f64; LANES] = c.data[k * c.stride + j0..k * c.stride + j0 + LANES]
                .try_into()
                .expect("a block of LANES");
            for l in 0..LANES {
                // Point minus node, as the row-major loop computes it.
                let t = col[l] - wk;
                acc[l] += t * t;
            }
        }
        let mut inv = [0.0f64; LANES];
        for l in 0..LANES {
            inv[l] = inverse_error(acc[l].sqrt(), offset);
        }
        // The sum itself stays sequential, in point order.
        for &v in inv.iter().take((c.len - j0).min(LANES)) {
            sum += v;
        }
        j0 += LANES;
    }
    super::formulas::harmonic_mean_error(sum, c.len)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn two_nearest_avx2(c: &Columns, x: &[f64]) -> (usize, f64, usize, f64) {
    two_nearest_body(c, x)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn two_nearest_hinted_avx2(c: &Columns, x: &[f64], hints: [usize; 2]) -> (usize, f64, usize, f64) {
    two_nearest_hinted_body(c, x, hints)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn nearest_avx2(c: &Columns, x: &[f64]) -> (usize, f64) {
    nearest_body(c, x)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn harmonic_mean_distance_avx2(c: &Columns, w: &[f64], offset: f64) -> f64 {
    harmonic_mean_distance_body(c, w, offset)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn two_nearest_avx512(c: &Columns, x: &[f64]) -> (usize, f64, usize, f64) {
    two_nearest_body(c, x)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn two_nearest_hinted_avx512(
    c: &Columns,
    x: &[f64],
    hints: [usize; 2],
) -> (usize, f64, usize, f64) {
    two_nearest_hinted_body(c, x, hints)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn nearest_avx512(c: &Columns, x: &[f64]) -> (usize, f64) {
    nearest_body(c, x)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn harmonic_mean_distance_avx512(c: &Columns, w: &[f64], offset: f64) -> f64 {
    harmonic_mean_distance_body(c, w, offset)
}

#[cfg(test)]
mod tests {
    use super::super::formulas::initial_restricting_distance;
    use super::super::mdl::{nearest, two_nearest};
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    type Found = (usize, f64, usize, f64);

    /// One SIMD build of the three kernels.
    struct Build {
        name: &'static str,
        two_nearest: unsafe fn(&Columns, &[f64]) -> Found,
        hinted: unsafe fn(&Columns, &[f64], [usize; 2]) -> Found,
        harmonic: unsafe fn(&Columns, &[f64], f64) -> f64,
        nearest: unsafe fn(&Columns, &[f64]) -> (usize, f64),
    }

    /// The SIMD builds this CPU can run (the dispatch picks only the widest).
    fn simd_builds() -> Vec<Build> {
        let mut builds = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                builds.push(Build {
                    name: "avx2",
                    two_nearest: two_nearest_avx2,
                    hinted: two_nearest_hinted_avx2,
                    harmonic: harmonic_mean_distance_avx2,
                    nearest: nearest_avx2,
                });
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                builds.push(Build {
                    name: "avx512f",
                    two_nearest: two_nearest_avx512,
                    hinted: two_nearest_hinted_avx512,
                    harmonic: harmonic_mean_distance_avx512,
                    nearest: nearest_avx512,
                });
            }
        }
        builds
    }

    /// A query that gives no finite distance (NaN, or so far that the squares overflow)
    /// finds what the row-major scan finds: index 0 at +∞; one that overflows for some
    /// vectors only, the nearest of the others.
    #[test]
    fn the_nearest_of_no_finite_distance_is_the_row_major_scans() {
        for dim in [2, 5, 18] {
            let w: Vec<f64> = (0..11 * dim).map(|k| (k % 7) as f64 - 3.0).collect();
            let c = Columns::from_rows(&w, dim);
            let mut far = vec![1e200; dim];
            far[0] = f64::NAN;
            for x in [vec![f64::NAN; dim], vec![1e200; dim], far] {
                let want = nearest(&w, dim, &x);
                assert_eq!(want.0, 0);
                assert_eq!(c.nearest(&x).0, want.0);
                assert_eq!(c.nearest(&x).1.to_bits(), want.1.to_bits());
            }
            let mut w = w;
            w[3 * dim..4 * dim].fill(1e200);
            let c = Columns::from_rows(&w, dim);
            let x = vec![1e200; dim];
            assert_eq!(c.nearest(&x), nearest(&w, dim, &x));
            assert_eq!(c.nearest(&x).0, 3);
        }
    }

    /// The kernels, in every build (AVX-512F and AVX2 when the CPU has them, portable
    /// always), give the row-major code's results bit for bit, ties and tails of a block
    /// included.
    #[test]
    fn kernels_match_the_row_major_scans_exactly() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for dim in [1, 2, 5, 6, 18] {
            for m in [1, 2, 7, 8, 9, 31, 100] {
                let mut w: Vec<f64> = (0..m * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
                if m > 3 {
                    // A duplicate vector: ties must go to the lower index.
                    let (a, b) = w.split_at_mut(2 * dim);
                    b[..dim].copy_from_slice(&a[..dim]);
                }
                let mut c = Columns::from_rows(&w, dim);
                for t in 0..50 {
                    let x: Vec<f64> = if t == 0 {
                        w[..dim].to_vec()
                    } else {
                        (0..dim).map(|_| rng.random_range(-1.2..1.2)).collect()
                    };
                    let one = |r: (usize, f64)| (r.0, r.1.to_bits());
                    let want = one(nearest(&w, dim, &x));
                    assert_eq!(one(c.nearest(&x)), want, "dim {dim}, m {m}");
                    assert_eq!(one(nearest_body(&c, &x)), want);
                    for build in simd_builds() {
                        // SAFETY: `simd_builds` lists only what the CPU has.
                        let got = unsafe { (build.nearest)(&c, &x) };
                        assert_eq!(one(got), want, "{}", build.name);
                    }
                    let want = two_nearest(&w, dim, &x);
                    let bits =
                        |r: (usize, f64, usize, f64)| (r.0, r.1.to_bits(), r.2, r.3.to_bits());
                    assert_eq!(bits(c.two_nearest(&x)), bits(want), "dim {dim}, m {m}");
                    assert_eq!(bits(two_nearest_body(&c, &x)), bits(want));
                    for build in simd_builds() {
                        // SAFETY: `simd_builds` lists only what the CPU has.
                        let got = unsafe { (build.two_nearest)(&c, &x) };
                        assert_eq!(bits(got), bits(want), "{}", build.name);
                    }
                    // Hints good, bad, repeated, out of range or none: the same answer.
                    for hints in [
                        [want.0, want.2],
                        [want.2, want.0],
                        [t % m, (t * 7) % m],
                        [t % m, t % m],
                        [m + 3, usize::MAX],
                    ] {
                        assert_eq!(
                            bits(c.two_nearest_hinted(&x, hints)),
                            bits(want),
                            "{hints:?}"
                        );
                        assert_eq!(bits(two_nearest_hinted_body(&c, &x, hints)), bits(want));
                        for build in simd_builds() {
                            // SAFETY: as above.
                            let got = unsafe { (build.hinted)(&c, &x, hints) };
                            assert_eq!(bits(got), bits(want), "{} {hints:?}", build.name);
                        }
                    }
                    let want = initial_restricting_distance(&w, &x, 0.01);
                    assert_eq!(c.harmonic_mean_distance(&x, 0.01).to_bits(), want.to_bits());
                    assert_eq!(
                        harmonic_mean_distance_body(&c, &x, 0.01).to_bits(),
                        want.to_bits()
                    );
                    for build in simd_builds() {
                        // SAFETY: as above.
                        let got = unsafe { (build.harmonic)(&c, &x, 0.01) };
                        assert_eq!(got.to_bits(), want.to_bits(), "{}", build.name);
                    }
                }
                // Edits keep the copy equal to a fresh layout of the edited rows.
                let row: Vec<f64> = (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect();
                c.push(&row);
                w.extend_from_slice(&row);
                c.set(0, &row);
                w[..dim].copy_from_slice(&row);
                c.swap_remove(m / 2);
                let last = w.len() / dim - 1;
                let moved = w[last * dim..].to_vec();
                w[m / 2 * dim..(m / 2 + 1) * dim].copy_from_slice(&moved);
                w.truncate(last * dim);
                let fresh = Columns::from_rows(&w, dim);
                assert_eq!(c.len, fresh.len);
                for k in 0..dim {
                    assert_eq!(
                        c.data[k * c.stride..k * c.stride + c.len],
                        fresh.data[k * fresh.stride..k * fresh.stride + fresh.len]
                    );
                }
            }
        }
    }
}
