//! Graphviz DOT export of a machine, in the style of the thesis's Figs. 30–31: states as
//! circles (Moore: with their output distribution), transitions labelled
//! `input / output : probability` (Mealy) or `input : probability` (Moore). JSON export is
//! serde on [`Machine`] itself: `serde_json::to_string(&machine)` reloads into an equal value.
use std::fmt::Write;

use super::machine::Machine;

fn name(names: Option<&[String]>, i: usize) -> String {
    names
        .and_then(|n| n.get(i).cloned())
        .unwrap_or_else(|| i.to_string())
}

fn escape(s: &str) -> String {
    s.replace('\\', "\\\\").replace('"', "\\\"")
}

impl Machine {
    /// The machine as a DOT digraph; symbol names default to their numbers. Transitions with
    /// probability below `min_prob` are left out (0 keeps everything).
    pub fn to_dot(
        &self,
        input_names: Option<&[String]>,
        output_names: Option<&[String]>,
        min_prob: f64,
    ) -> String {
        let ssm = &self.ssm;
        let mut s = String::new();
        let _ = writeln!(s, "digraph ssm {{");
        let _ = writeln!(s, "  rankdir=LR;");
        let _ = writeln!(s, "  node [shape=circle];");
        for q in 0..ssm.n_states() {
            let mut label = format!("q{q}");
            if ssm.is_moore() {
                for o in ssm.state_outputs(q) {
                    let _ = write!(
                        label,
                        "\\n{} {:.2}",
                        escape(&name(output_names, o.y as usize)),
                        o.p
                    );
                }
            }
            let _ = writeln!(s, "  q{q} [label=\"{label}\"];");
        }
        for q in 0..ssm.n_states() {
            for g in ssm.groups_of(q) {
                let xi = escape(&name(input_names, g.x as usize));
                // Moore: one edge per next state, outputs summed away.
                let mut lines: Vec<(u32, String, f64)> = Vec::new();
                for e in ssm.edges_of(g) {
                    if ssm.is_moore() {
                        match lines.iter_mut().find(|l| l.0 == e.next) {
                            Some(l) => l.2 += e.p,
                            None => lines.push((e.next, String::new(), e.p)),
                        }
                    } else {
                        lines.push((
                            e.next,
                            format!(" / {}", escape(&name(output_names, e.y as usize))),
                            e.p,
                        ));
                    }
                }
                for (next, out, p) in lines {
                    if p < min_prob {
                        continue;
                    }
                    let _ = writeln!(s, "  q{q} -> q{next} [label=\"{xi}{out} : {p:.2}\"];");
                }
            }
        }
        let _ = writeln!(s, "}}");
        s
    }
}
