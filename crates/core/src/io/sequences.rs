//! The sequences file of `pushlearn extract` and `pushlearn parse`: JSON lines, one sequence
//! per line, `{"steps": [{"input": I, "state": [..], "output": O}, …]}`, where I and O are each
//! either an array of numbers (a vector, quantized by the caller) or a string (a symbol).
//! Step t is the event ⟨state(t), input(t), output(t−1), output(t), state(t+1)⟩ (DESIGN §2).
//!
//! The whole file must be consistent: one state dimension, and for inputs (and for outputs)
//! either symbols everywhere or vectors of one dimension everywhere. Numbers must be finite.
//! Blank lines are skipped. Every error names the line (1-based) and the field
//! (`steps[3].state`), and nothing is returned on error.
use serde_json::Value;

/// An input or output as written in the file.
#[derive(Clone, Debug, PartialEq)]
pub enum Symbol {
    Name(String),
    Vector(Vec<f64>),
}

/// Whether a column holds names or vectors (with their dimension).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Names,
    Vectors(usize),
}

/// One sequence of the file.
#[derive(Clone, Debug, PartialEq)]
pub struct RawSequence {
    /// Line of the file (1-based).
    pub line: usize,
    /// state(0..m), row-major.
    pub states: Vec<f64>,
    pub inputs: Vec<Symbol>,
    pub outputs: Vec<Symbol>,
}

impl RawSequence {
    pub fn len(&self) -> usize {
        self.inputs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.inputs.is_empty()
    }
}

/// A whole, validated file.
#[derive(Clone, Debug, PartialEq)]
pub struct SequencesFile {
    pub sequences: Vec<RawSequence>,
    pub state_dim: usize,
    pub input_kind: Kind,
    pub output_kind: Kind,
}

/// What is wrong, and where.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("line {line}{}: {message}", if field.is_empty() { String::new() } else { format!(", field `{field}`") })]
pub struct SequencesError {
    pub line: usize,
    pub field: String,
    pub message: String,
}

fn err(line: usize, field: impl Into<String>, message: impl Into<String>) -> SequencesError {
    SequencesError {
        line,
        field: field.into(),
        message: message.into(),
    }
}

fn numbers(v: &Value, line: usize, field: &str) -> Result<Vec<f64>, SequencesError> {
    let Value::Array(a) = v else {
        return Err(err(line, field, "expected an array of numbers"));
    };
    if a.is_empty() {
        return Err(err(line, field, "empty array"));
    }
    a.iter()
        .enumerate()
        .map(|(i, x)| match x.as_f64() {
            Some(f) if f.is_finite() => Ok(f),
            _ => Err(err(
                line,
                format!("{field}[{i}]"),
                format!("expected a finite number, found {x}"),
            )),
        })
        .collect()
}

fn symbol(v: &Value, line: usize, field: &str) -> Result<Symbol, SequencesError> {
    match v {
        Value::String(s) => Ok(Symbol::Name(s.clone())),
        Value::Array(_) => numbers(v, line, field).map(Symbol::Vector),
        _ => Err(err(
            line,
            field,
            "expected a string (symbol) or an array of numbers (vector)",
        )),
    }
}

/// Keeps one kind per column; the first sequence's kind fixes it.
fn check_kind(
    kind: &mut Option<(Kind, usize)>,
    s: &Symbol,
    line: usize,
    field: &str,
) -> Result<(), SequencesError> {
    let k = match s {
        Symbol::Name(_) => Kind::Names,
        Symbol::Vector(v) => Kind::Vectors(v.len()),
    };
    match kind {
        None => {
            *kind = Some((k, line));
            Ok(())
        }
        Some((want, _)) if *want == k => Ok(()),
        Some((want, first)) => {
            let describe = |k: &Kind| match k {
                Kind::Names => "a string symbol".to_string(),
                Kind::Vectors(d) => format!("a vector of {d} numbers"),
            };
            Err(err(
                line,
                field,
                format!(
                    "mixed dimensions: {} here, but {} on line {first}",
                    describe(&k),
                    describe(want)
                ),
            ))
        }
    }
}

/// Reads and validates a sequences file's text.
pub fn read_sequences(text: &str) -> Result<SequencesFile, SequencesError> {
    let mut sequences = Vec::new();
    let mut state_dim: Option<(usize, usize)> = None;
    let mut input_kind = None;
    let mut output_kind = None;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        if raw.trim().is_empty() {
            continue;
        }
        let v: Value =
            serde_json::from_str(raw).map_err(|e| err(line, "", format!("not valid JSON: {e}")))?;
        let Value::Object(obj) = &v else {
            return Err(err(line, "", "expected a JSON object {\"steps\": [...]}"));
        };
        if let Some(k) = obj.keys().find(|k| k.as_str() != "steps") {
            return Err(err(line, k.as_str(), "unknown field"));
        }
        let Some(steps) = obj.get("steps") else {
            return Err(err(line, "steps", "missing field"));
        };
        let Value::Array(steps) = steps else {
            return Err(err(line, "steps", "expected an array of steps"));
        };
        if steps.is_empty() {
            return Err(err(
                line,
                "steps",
                "empty sequence: at least one step is needed",
            ));
        }
        let mut seq = RawSequence {
            line,
            states: Vec::new(),
            inputs: Vec::new(),
            outputs: Vec::new(),
        };
        for (t, step) in steps.iter().enumerate() {
            let at = |f: &str| format!("steps[{t}].{f}");
            let Value::Object(so) = step else {
                return Err(err(line, format!("steps[{t}]"), "expected an object"));
            };
            if let Some(k) = so
                .keys()
                .find(|k| !matches!(k.as_str(), "input" | "state" | "output"))
            {
                return Err(err(line, at(k), "unknown field"));
            }
            let get = |f: &str| so.get(f).ok_or_else(|| err(line, at(f), "missing field"));
            let state = numbers(get("state")?, line, &at("state"))?;
            match state_dim {
                None => state_dim = Some((state.len(), line)),
                Some((d, first)) if d != state.len() => {
                    return Err(err(
                        line,
                        at("state"),
                        format!(
                            "mixed dimensions: {} numbers here, {d} on line {first}",
                            state.len()
                        ),
                    ));
                }
                Some(_) => {}
            }
            let input = symbol(get("input")?, line, &at("input"))?;
            check_kind(&mut input_kind, &input, line, &at("input"))?;
            let output = symbol(get("output")?, line, &at("output"))?;
            check_kind(&mut output_kind, &output, line, &at("output"))?;
            seq.states.extend(state);
            seq.inputs.push(input);
            seq.outputs.push(output);
        }
        sequences.push(seq);
    }
    match (state_dim, input_kind, output_kind) {
        (Some((state_dim, _)), Some((input_kind, _)), Some((output_kind, _))) => {
            Ok(SequencesFile {
                sequences,
                state_dim,
                input_kind,
                output_kind,
            })
        }
        _ => Err(err(1, "", "no sequences in the file")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_symbols_and_vectors() {
        let text = r#"{"steps": [{"input": "a", "state": [0, 1], "output": [0.5]}, {"input": "b", "state": [1, 1], "output": [1.5]}]}

{"steps": [{"input": "a", "state": [2, 1e-3], "output": [2]}]}"#;
        let f = read_sequences(text).unwrap();
        assert_eq!(f.state_dim, 2);
        assert_eq!(f.input_kind, Kind::Names);
        assert_eq!(f.output_kind, Kind::Vectors(1));
        assert_eq!(f.sequences.len(), 2);
        assert_eq!(f.sequences[1].line, 3);
        assert_eq!(f.sequences[0].states, vec![0.0, 1.0, 1.0, 1.0]);
        assert_eq!(f.sequences[0].inputs[1], Symbol::Name("b".into()));
    }

    fn fails(text: &str) -> SequencesError {
        read_sequences(text).unwrap_err()
    }

    #[test]
    fn errors_name_line_and_field() {
        let ok = r#"{"steps": [{"input": "a", "state": [0, 1], "output": "x"}]}"#;
        let e = fails(&format!("{ok}\n{{\"steps\": [}}"));
        assert_eq!(e.line, 2);
        assert!(e.message.contains("not valid JSON"), "{e}");
        let e = fails(&format!(
            "{ok}\n{ok}\n{{\"steps\": [{{\"input\": \"a\", \"state\": [0, 1, 2], \"output\": \"x\"}}]}}"
        ));
        assert_eq!((e.line, e.field.as_str()), (3, "steps[0].state"));
        assert!(e.message.contains("mixed dimensions"), "{e}");
        let e = fails(&format!("{ok}\n{{\"steps\": []}}"));
        assert_eq!((e.line, e.field.as_str()), (2, "steps"));
        assert!(
            e.to_string()
                .contains("line 2, field `steps`: empty sequence")
        );
        let e = fails(r#"{"steps": [{"input": "a", "state": [0, "z"], "output": "x"}]}"#);
        assert_eq!(e.field, "steps[0].state[1]");
        let e = fails(
            r#"{"steps": [{"input": "a", "state": [0], "output": "x"}, {"input": [1], "state": [0], "output": "x"}]}"#,
        );
        assert_eq!(e.field, "steps[1].input");
        let e = fails(r#"{"steps": [{"input": "a", "output": "x"}]}"#);
        assert_eq!(e.field, "steps[0].state");
        assert!(e.message.contains("missing"));
        let e = fails(r#"{"steps": [{"input": "a", "state": [1], "output": "x", "oops": 1}]}"#);
        assert_eq!(e.field, "steps[0].oops");
        assert!(fails("\n\n").message.contains("no sequences"));
    }
}
