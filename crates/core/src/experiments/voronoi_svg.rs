//! SVG figures of 2-D quantizations like the thesis's Figs. 22–24 (points, prototypes as red
//! circles, their Voronoi cells and graph edges) and Fig. 25 (the MDL history of a run).
//!
//! Voronoi cells are computed exactly by clipping the plot rectangle with the bisector
//! half-plane of every other prototype (O(M²) per figure, fine for a few hundred nodes) and
//! written as hand-made SVG; the MDL history is a `plotters` line chart.
use crate::quantize::{Points, RobustGng};
use plotters::prelude::*;

type P2 = [f64; 2];

/// Clip polygon `poly` to the half-plane {p : (p − m)·n ≤ 0} (Sutherland–Hodgman).
fn clip(poly: &[P2], m: P2, n: P2) -> Vec<P2> {
    let side = |p: &P2| (p[0] - m[0]) * n[0] + (p[1] - m[1]) * n[1];
    let mut out = Vec::with_capacity(poly.len() + 1);
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        let (sa, sb) = (side(&a), side(&b));
        if sa <= 0.0 {
            out.push(a);
        }
        if (sa <= 0.0) != (sb <= 0.0) {
            let t = sa / (sa - sb);
            out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
        }
    }
    out
}

/// The Voronoi cell of prototype `i` inside the rectangle `lo..hi`.
pub fn voronoi_cell(protos: &[P2], i: usize, lo: P2, hi: P2) -> Vec<P2> {
    let mut poly = vec![lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]];
    let wi = protos[i];
    for (j, wj) in protos.iter().enumerate() {
        if j == i || poly.is_empty() {
            continue;
        }
        let m = [(wi[0] + wj[0]) / 2.0, (wi[1] + wj[1]) / 2.0];
        let n = [wj[0] - wi[0], wj[1] - wi[1]];
        if n == [0.0, 0.0] {
            continue;
        }
        poly = clip(&poly, m, n);
    }
    poly
}

/// Points, Voronoi cells, edges and prototypes of a 2-D quantizer as an SVG document.
/// Only the first two coordinates are drawn.
pub fn quantization_svg(data: &Points, q: &RobustGng, title: &str) -> String {
    let (w, h, pad) = (640.0, 640.0, 30.0);
    let protos: Vec<P2> = q
        .prototypes()
        .map(|p| [p[0], p.get(1).copied().unwrap_or(0.0)])
        .collect();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in data
        .rows()
        .map(|r| [r[0], r.get(1).copied().unwrap_or(0.0)])
        .chain(protos.iter().copied())
    {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    for k in 0..2 {
        let m = 0.05 * (hi[k] - lo[k]).max(1e-9);
        lo[k] -= m;
        hi[k] += m;
    }
    let scale = ((w - 2.0 * pad) / (hi[0] - lo[0])).min((h - 2.0 * pad) / (hi[1] - lo[1]));
    // Equal scales on both axes, the drawing centred in the square.
    let xoff = ((w - 2.0 * pad) - (hi[0] - lo[0]) * scale) / 2.0;
    let yoff = ((h - 2.0 * pad) - (hi[1] - lo[1]) * scale) / 2.0;
    let tx = |p: P2| {
        (
            pad + xoff + (p[0] - lo[0]) * scale,
            h - pad - yoff - (p[1] - lo[1]) * scale,
        )
    };
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{pad}\" y=\"20\" font-size=\"14\" font-family=\"sans-serif\">{}</text>\n",
        xml_escape(title)
    );
    for i in 0..protos.len() {
        let cell = voronoi_cell(&protos, i, lo, hi);
        if cell.len() < 3 {
            continue;
        }
        let pts: Vec<String> = cell
            .iter()
            .map(|&p| {
                let (x, y) = tx(p);
                format!("{x:.1},{y:.1}")
            })
            .collect();
        s.push_str(&format!(
            "<polygon points=\"{}\" fill=\"none\" stroke=\"#3060c0\" stroke-width=\"0.8\"/>\n",
            pts.join(" ")
        ));
    }
    for r in data.rows() {
        let (x, y) = tx([r[0], r.get(1).copied().unwrap_or(0.0)]);
        s.push_str(&format!(
            "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"1.2\" fill=\"#333\"/>\n"
        ));
    }
    for (i, j) in q.edges() {
        let (x1, y1) = tx(protos[i]);
        let (x2, y2) = tx(protos[j]);
        s.push_str(&format!(
            "<line x1=\"{x1:.1}\" y1=\"{y1:.1}\" x2=\"{x2:.1}\" y2=\"{y2:.1}\" stroke=\"#999\" stroke-width=\"0.6\"/>\n"
        ));
    }
    for &p in &protos {
        let (x, y) = tx(p);
        s.push_str(&format!(
            "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"4\" fill=\"none\" stroke=\"red\" stroke-width=\"1.6\"/>\n"
        ));
    }
    s.push_str("</svg>\n");
    s
}

fn xml_escape(t: &str) -> String {
    t.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// A chart that plotters could not draw.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw the chart: {0}")]
pub struct PlotError(String);

/// The MDL value at every evaluation of a run (Fig. 25) as an SVG line chart.
pub fn mdl_history_svg(history: &[f64], title: &str) -> Result<String, PlotError> {
    let mut out = String::new();
    draw_history(&mut out, history, title).map_err(|e| PlotError(e.to_string()))?;
    Ok(out)
}

fn draw_history(
    out: &mut String,
    history: &[f64],
    title: &str,
) -> Result<(), Box<dyn std::error::Error>> {
    {
        let root = SVGBackend::with_string(out, (640, 400)).into_drawing_area();
        root.fill(&WHITE)?;
        let (lo, hi) = history
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let (lo, hi) = if lo.is_finite() && hi > lo {
            (lo, hi)
        } else {
            (0.0, 1.0)
        };
        let margin = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(70)
            .build_cartesian_2d(0usize..history.len().max(2), (lo - margin)..(hi + margin))?;
        chart
            .configure_mesh()
            .x_desc("evaluation (every λ samples)")
            .y_desc("MDL (bits)")
            .draw()?;
        chart.draw_series(LineSeries::new(
            history.iter().enumerate().map(|(i, &v)| (i, v)),
            &BLUE,
        ))?;
        root.present()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voronoi_cells_of_two_points_split_the_box() {
        let protos = [[0.0, 0.0], [2.0, 0.0]];
        let c = voronoi_cell(&protos, 0, [-1.0, -1.0], [3.0, 1.0]);
        let xmax = c.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max);
        assert!((xmax - 1.0).abs() < 1e-12);
        // Shoelace area: the left half of the 4×2 box.
        let area: f64 = (0..c.len())
            .map(|i| {
                let (a, b) = (c[i], c[(i + 1) % c.len()]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum::<f64>()
            .abs()
            / 2.0;
        assert!((area - 4.0).abs() < 1e-12);
    }
}
