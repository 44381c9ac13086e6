//! A validated, flat, row-major point set: the input of every quantizer routine.
//!
//! Validation happens once, here: dimension ≥ 1, every value finite, every row the same
//! length. Training code can then index without checks. Rows are stored contiguously
//! (`data[i*dim .. (i+1)*dim]`) because the hot loops scan them linearly.
use super::Error;
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Points {
    dim: usize,
    data: Vec<f64>,
}

impl Points {
    /// A point set from row-major values. Refuses dimension 0, a length that is not a
    /// multiple of `dim`, and NaN or infinite values (naming the first bad row and column).
    pub fn new(dim: usize, data: Vec<f64>) -> Result<Points, Error> {
        if dim == 0 {
            return Err(Error::ZeroDimension);
        }
        if !data.len().is_multiple_of(dim) {
            return Err(Error::Ragged {
                len: data.len(),
                dim,
            });
        }
        if let Some(pos) = data.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                row: pos / dim,
                column: pos % dim,
                value: data[pos],
            });
        }
        Ok(Points { dim, data })
    }

    /// A point set from rows; all rows must have the length of the first. An empty slice
    /// has no dimension to infer and is refused.
    pub fn from_rows(rows: &[Vec<f64>]) -> Result<Points, Error> {
        let first = rows.first().ok_or(Error::Empty)?;
        let dim = first.len();
        if dim == 0 {
            return Err(Error::ZeroDimension);
        }
        let mut data = Vec::with_capacity(dim * rows.len());
        for (i, r) in rows.iter().enumerate() {
            if r.len() != dim {
                return Err(Error::RowLength {
                    row: i,
                    got: r.len(),
                    expected: dim,
                });
            }
            data.extend_from_slice(r);
        }
        Points::new(dim, data)
    }

    /// An empty set of the given dimension, to be grown with [`Points::push`].
    pub fn empty(dim: usize) -> Result<Points, Error> {
        Points::new(dim, Vec::new())
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    pub fn len(&self) -> usize {
        self.data.len() / self.dim
    }

    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }

    pub fn rows(&self) -> impl Iterator<Item = &[f64]> {
        self.data.chunks_exact(self.dim)
    }

    /// The row-major values.
    pub fn as_slice(&self) -> &[f64] {
        &self.data
    }

    /// Append one row (a region's data set grows by the steps of each new trial).
    pub fn push(&mut self, row: &[f64]) -> Result<(), Error> {
        if row.len() != self.dim {
            return Err(Error::RowLength {
                row: self.len(),
                got: row.len(),
                expected: self.dim,
            });
        }
        if let Some(c) = row.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                row: self.len(),
                column: c,
                value: row[c],
            });
        }
        self.data.extend_from_slice(row);
        Ok(())
    }

    /// Append all rows of another set of the same dimension.
    pub fn extend(&mut self, other: &Points) -> Result<(), Error> {
        if other.dim != self.dim {
            return Err(Error::DimensionMismatch {
                got: other.dim,
                expected: self.dim,
            });
        }
        self.data.extend_from_slice(&other.data);
        Ok(())
    }

    /// The same multiset of rows in lexicographic order. Training works on this copy, so
    /// that results depend on the seed and the *set* of points, never on their order in a
    /// file (DESIGN §3): both the random draws (by index) and every floating-point sum over
    /// the data then see the same sequence.
    pub fn canonical(&self) -> Points {
        let mut idx: Vec<usize> = (0..self.len()).collect();
        idx.sort_by(|&a, &b| cmp_rows(self.row(a), self.row(b)));
        let mut data = Vec::with_capacity(self.data.len());
        for i in idx {
            data.extend_from_slice(self.row(i));
        }
        Points {
            dim: self.dim,
            data,
        }
    }

    /// Per-dimension minimum and maximum (`None` for an empty set).
    pub fn bounds(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        if self.is_empty() {
            return None;
        }
        let mut lo = self.row(0).to_vec();
        let mut hi = lo.clone();
        for r in self.rows() {
            for k in 0..self.dim {
                lo[k] = lo[k].min(r[k]);
                hi[k] = hi[k].max(r[k]);
            }
        }
        Some((lo, hi))
    }
}

fn cmp_rows(a: &[f64], b: &[f64]) -> Ordering {
    for (x, y) in a.iter().zip(b) {
        match x.total_cmp(y) {
            Ordering::Equal => continue,
            o => return o,
        }
    }
    Ordering::Equal
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_bad_shapes_and_values() {
        assert_eq!(Points::new(0, vec![]), Err(Error::ZeroDimension));
        assert_eq!(
            Points::new(2, vec![1.0, 2.0, 3.0]),
            Err(Error::Ragged { len: 3, dim: 2 })
        );
        match Points::new(2, vec![1.0, 2.0, 3.0, f64::NAN]) {
            Err(Error::NonFinite {
                row: 1, column: 1, ..
            }) => {}
            other => panic!("unexpected {other:?}"),
        }
        assert_eq!(
            Points::from_rows(&[vec![1.0, 2.0], vec![3.0]]),
            Err(Error::RowLength {
                row: 1,
                got: 1,
                expected: 2
            })
        );
        let mut p = Points::from_rows(&[vec![1.0, 2.0]]).unwrap();
        assert!(p.push(&[f64::INFINITY, 0.0]).is_err());
        assert!(p.push(&[1.0]).is_err());
        p.push(&[0.5, 0.5]).unwrap();
        assert_eq!(p.len(), 2);
        assert_eq!(p.row(1), &[0.5, 0.5]);
    }

    #[test]
    fn canonical_ignores_order() {
        let a = Points::from_rows(&[vec![1.0, 2.0], vec![0.0, 5.0], vec![1.0, 1.0]]).unwrap();
        let b = Points::from_rows(&[vec![1.0, 1.0], vec![1.0, 2.0], vec![0.0, 5.0]]).unwrap();
        assert_eq!(a.canonical(), b.canonical());
        assert_eq!(a.canonical().row(0), &[0.0, 5.0]);
        assert_eq!(a.bounds(), Some((vec![0.0, 1.0], vec![1.0, 5.0])));
    }
}
