//! An SVG drawing of one trial, for a person checking what happened: a top view (x–y) and a
//! side view (y–z, the push runs along −y) of the finger's and the object's paths, with the
//! object's outline and the finger at five moments (start, quarters, end; darker is later).
//! Hand-written SVG: plotters adds nothing for a handful of polygons.
use std::fmt::Write;

use super::scene::Cuboid;
use crate::geometry::pose_to_isometry;
use crate::trial::Trial;

const PANEL: f64 = 360.0;
const MARGIN: f64 = 20.0;
const HEADER: f64 = 30.0;

/// The 12 edges of a cuboid as pairs of corner indices (corners as in [`Cuboid::corners`]).
const EDGES: [(usize, usize); 12] = [
    (0, 1),
    (2, 3),
    (4, 5),
    (6, 7),
    (0, 2),
    (1, 3),
    (4, 6),
    (5, 7),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
];

/// World-space box shown in the panels: the union of all object corners and finger
/// positions, squared so both axes share one scale.
struct View {
    min: [f64; 3],
    size: f64,
}

impl View {
    fn to_px(&self, a: f64, amin: f64, b: f64, bmin: f64, x0: f64) -> (f64, f64) {
        let s = (PANEL - 2.0 * MARGIN) / self.size;
        (
            x0 + MARGIN + (a - amin) * s,
            HEADER + PANEL - MARGIN - (b - bmin) * s,
        )
    }
    fn top(&self, p: [f64; 3]) -> (f64, f64) {
        self.to_px(p[0], self.min[0], p[1], self.min[1], 0.0)
    }
    fn side(&self, p: [f64; 3]) -> (f64, f64) {
        // Looking along +x: y grows to the left would mirror the top view; keep y to the right.
        self.to_px(p[1], self.min[1], p[2], self.min[2], PANEL)
    }
}

fn world_corners(trial_pose: &[f64; 6], cuboids: &[Cuboid]) -> Vec<[[f64; 3]; 8]> {
    let iso = pose_to_isometry(trial_pose);
    cuboids
        .iter()
        .map(|c| {
            c.corners().map(|p| {
                let w = iso * nalgebra::Point3::new(p[0], p[1], p[2]);
                [w.x, w.y, w.z]
            })
        })
        .collect()
}

/// The SVG text for `trial`, with the object made of `cuboids` and a finger of `radius`.
pub fn render_svg(trial: &Trial, cuboids: &[Cuboid], radius: f64, title: &str) -> String {
    let n = trial.steps.len();
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut grow = |p: [f64; 3], r: f64| {
        for d in 0..3 {
            if p[d].is_finite() {
                lo[d] = lo[d].min(p[d] - r);
                hi[d] = hi[d].max(p[d] + r);
            }
        }
    };
    for s in &trial.steps {
        grow([s.finger[0], s.finger[1], s.finger[2]], radius);
        for c in world_corners(&s.object, cuboids) {
            for p in c {
                grow(p, 0.0);
            }
        }
    }
    grow([0.0, 0.0, 0.0], 0.0);
    let size = (0..3).map(|d| hi[d] - lo[d]).fold(0.05, f64::max) * 1.05;
    let view = View { min: lo, size };
    let scale = (PANEL - 2.0 * MARGIN) / size;

    let mut svg = String::new();
    let w = 2.0 * PANEL;
    let h = PANEL + HEADER;
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}">"#
    );
    let _ = writeln!(svg, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(
        svg,
        r#"<text x="10" y="20" font-family="sans-serif" font-size="14">{}</text>"#,
        escape(title)
    );
    for (x0, label) in [
        (0.0, "top view (x right, y up)"),
        (PANEL, "side view (y right, z up)"),
    ] {
        let _ = writeln!(
            svg,
            r##"<rect x="{}" y="{HEADER}" width="{PANEL}" height="{PANEL}" fill="none" stroke="#999"/>"##,
            x0 + 0.5
        );
        let _ = writeln!(
            svg,
            r##"<text x="{}" y="{}" font-family="sans-serif" font-size="11" fill="#555">{label}</text>"##,
            x0 + 6.0,
            HEADER + 14.0
        );
    }
    // The table top in the side view.
    let (ta, tb) = (
        view.side([0.0, lo[1], 0.0]),
        view.side([0.0, lo[1] + size, 0.0]),
    );
    let _ = writeln!(
        svg,
        r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#8b5a2b" stroke-width="2"/>"##,
        ta.0, ta.1, tb.0, tb.1
    );

    let moments: Vec<usize> = if n == 0 {
        vec![]
    } else {
        let mut m: Vec<usize> = (0..5).map(|k| k * (n - 1) / 4).collect();
        m.dedup();
        m
    };
    for (i, &t) in moments.iter().enumerate() {
        let shade = 200 - (i * 200) / moments.len().max(1);
        let colour = format!("rgb({shade},{shade},255)");
        let step = &trial.steps[t];
        for corners in world_corners(&step.object, cuboids) {
            for (a, b) in EDGES {
                for proj in [View::top as fn(&View, [f64; 3]) -> (f64, f64), View::side] {
                    let p = proj(&view, corners[a]);
                    let q = proj(&view, corners[b]);
                    let _ = writeln!(
                        svg,
                        r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{colour}" stroke-width="1"/>"#,
                        p.0, p.1, q.0, q.1
                    );
                }
            }
        }
        let f = [step.finger[0], step.finger[1], step.finger[2]];
        let fshade = 220 - (i * 220) / moments.len().max(1);
        for (cx, cy) in [view.top(f), view.side(f)] {
            let _ = writeln!(
                svg,
                r#"<circle cx="{cx:.1}" cy="{cy:.1}" r="{:.1}" fill="rgb(255,{fshade},{fshade})" fill-opacity="0.6" stroke="rgb(200,0,0)"/>"#,
                radius * scale
            );
        }
    }
    // Paths: finger centre (red) and object origin (blue).
    for (colour, pick) in [
        ("rgb(200,0,0)", 0usize), // finger
        ("rgb(0,0,160)", 1usize), // object
    ] {
        for proj in [View::top as fn(&View, [f64; 3]) -> (f64, f64), View::side] {
            let pts: Vec<String> = trial
                .steps
                .iter()
                .map(|s| {
                    let p = if pick == 0 { s.finger } else { s.object };
                    let (x, y) = proj(&view, [p[0], p[1], p[2]]);
                    format!("{x:.1},{y:.1}")
                })
                .collect();
            let _ = writeln!(
                svg,
                r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="1.5"/>"#,
                pts.join(" ")
            );
        }
    }
    svg.push_str("</svg>\n");
    svg
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}
