//! A strict CSV reader for point sets: one point per row, comma-separated floats, any
//! dimension, an optional header row.
//!
//! Rules: blank lines (and a trailing newline) are skipped; fields are trimmed; the first
//! non-blank line is a header when *none* of its fields parses as a number (a line mixing
//! numbers and words is data with a bad field); every data row must have the width of the
//! first. Errors name the 1-based line and column, so a user can find the bad value.
use crate::quantize::Points;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CsvError {
    #[error("no data rows (the file is empty or holds only a header)")]
    Empty,
    #[error("line {line}: {got} columns, expected {expected} like the first data row")]
    Ragged {
        line: usize,
        got: usize,
        expected: usize,
    },
    #[error("line {line}, column {column}: {text:?} is not a number")]
    NotANumber {
        line: usize,
        column: usize,
        text: String,
    },
    #[error("line {line}, column {column}: {text:?} is not a finite number")]
    NotFinite {
        line: usize,
        column: usize,
        text: String,
    },
}

/// Parse CSV text into points.
pub fn parse_points(text: &str) -> Result<Points, CsvError> {
    let mut data = Vec::new();
    let mut dim: Option<usize> = None;
    let mut seen_first = false;
    for (idx, raw) in text.lines().enumerate() {
        let line = idx + 1;
        let raw = raw.trim();
        if raw.is_empty() {
            continue;
        }
        let fields: Vec<&str> = raw.split(',').map(str::trim).collect();
        if !seen_first {
            seen_first = true;
            if fields.iter().all(|f| f.parse::<f64>().is_err()) {
                continue;
            }
        }
        match dim {
            None => dim = Some(fields.len()),
            Some(d) if d != fields.len() => {
                return Err(CsvError::Ragged {
                    line,
                    got: fields.len(),
                    expected: d,
                });
            }
            Some(_) => {}
        }
        for (c, f) in fields.iter().enumerate() {
            let v: f64 = f.parse().map_err(|_| CsvError::NotANumber {
                line,
                column: c + 1,
                text: f.to_string(),
            })?;
            if !v.is_finite() {
                return Err(CsvError::NotFinite {
                    line,
                    column: c + 1,
                    text: f.to_string(),
                });
            }
            data.push(v);
        }
    }
    let dim = dim.ok_or(CsvError::Empty)?;
    // Width ≥ 1 (a non-blank line has a field) and every value finite: cannot fail.
    Points::new(dim, data).map_err(|_| CsvError::Empty)
}

/// Render points as CSV (no header), the inverse of [`parse_points`].
pub fn to_csv(points: &Points) -> String {
    let mut s = String::new();
    for r in points.rows() {
        let fields: Vec<String> = r.iter().map(|v| format!("{v}")).collect();
        s.push_str(&fields.join(","));
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_with_and_without_header() {
        let p = parse_points("x,y\n1,2\n\n3.5, -4e-1\n").unwrap();
        assert_eq!(p.dim(), 2);
        assert_eq!(p.as_slice(), &[1.0, 2.0, 3.5, -0.4]);
        let q = parse_points("1\n2\n").unwrap();
        assert_eq!((q.dim(), q.len()), (1, 2));
        assert_eq!(parse_points(&to_csv(&p)).unwrap(), p);
    }

    #[test]
    fn errors_name_line_and_column() {
        assert_eq!(parse_points(""), Err(CsvError::Empty));
        assert_eq!(parse_points("a,b\n\n"), Err(CsvError::Empty));
        assert_eq!(
            parse_points("1,2\n3\n"),
            Err(CsvError::Ragged {
                line: 2,
                got: 1,
                expected: 2
            })
        );
        let e = parse_points("a,b\n1,2\n3,x\n").unwrap_err();
        assert_eq!(
            e,
            CsvError::NotANumber {
                line: 3,
                column: 2,
                text: "x".into()
            }
        );
        assert!(e.to_string().contains("line 3, column 2"));
        assert!(matches!(
            parse_points("1,NaN\n"),
            Err(CsvError::NotFinite {
                line: 1,
                column: 2,
                ..
            })
        ));
        assert!(matches!(
            parse_points("1,2\n-inf,2\n"),
            Err(CsvError::NotFinite {
                line: 2,
                column: 1,
                ..
            })
        ));
        // A first line mixing numbers and words is data with a bad field, not a header.
        assert!(matches!(
            parse_points("1,y\n1,2\n"),
            Err(CsvError::NotANumber {
                line: 1,
                column: 2,
                ..
            })
        ));
    }
}
