// Small SVG chart helpers for the pushlearn dashboard: axes with ticks, lines, legends and a
// state-machine graph. No library: the page must work offline from the binary alone.
//
// Every chart is one <svg data-chart="NAME" data-points="N"> so that tests (and people) can
// tell an empty chart from a drawn one; an empty chart says "no data yet".
"use strict";

const Charts = (() => {
  const NS = "http://www.w3.org/2000/svg";
  const MUTED = "#8a8f98";

  function el(tag, attrs, text) {
    const e = document.createElementNS(NS, tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v !== undefined && v !== null) e.setAttribute(k, String(v));
    }
    if (text !== undefined) e.textContent = String(text);
    return e;
  }

  // One colour per region id, stable across charts and reloads: a fixed palette for the first
  // ids, then golden-angle hues so later regions stay distinguishable.
  const PALETTE = ["#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#b07aa1",
                   "#76b7b2", "#edc948", "#ff9da7", "#9c755f", "#8cd17d"];
  function regionColor(id) {
    const n = Number(id);
    if (Number.isInteger(n) && n >= 0 && n < PALETTE.length) return PALETTE[n];
    const hue = (Math.abs(n) * 137.508) % 360;
    return `hsl(${hue.toFixed(0)}, 55%, 55%)`;
  }

  // "Nice" tick values covering [lo, hi] with about `count` steps (1, 2, 5 × 10^k).
  function niceTicks(lo, hi, count) {
    if (!(hi > lo)) {
      const d = lo === 0 ? 1 : Math.abs(lo) * 0.1;
      lo -= d;
      hi += d;
    }
    const raw = (hi - lo) / Math.max(1, count);
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const norm = raw / mag;
    const step = (norm >= 5 ? 10 : norm >= 2 ? 5 : norm >= 1 ? 2 : 1) * mag;
    const start = Math.floor(lo / step + 1e-9) * step;
    const end = Math.ceil(hi / step - 1e-9) * step;
    const ticks = [];
    for (let v = start; v <= end + step * 1e-6; v += step) ticks.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    return { ticks, step, lo: start, hi: end };
  }

  function fmtTick(v, step) {
    if (step >= 1 || v === 0) return Math.abs(v) >= 1e5 ? v.toExponential(0) : String(Math.round(v));
    const digits = Math.min(6, Math.max(0, -Math.floor(Math.log10(step))));
    return v.toFixed(digits);
  }

  function clear(container) {
    while (container.firstChild) container.removeChild(container.firstChild);
  }

  function emptySvg(container, name, width, height, message) {
    clear(container);
    const svg = el("svg", {
      viewBox: `0 0 ${width} ${height}`, class: "chart-svg", role: "img",
      "data-chart": name, "data-points": 0, "aria-label": `${name}: ${message}`,
    });
    svg.appendChild(el("text", { x: width / 2, y: height / 2, class: "empty", "text-anchor": "middle" }, message));
    container.appendChild(svg);
    return svg;
  }

  // Legend entries laid out left to right, wrapping; returns its height.
  function legend(svg, entries, x0, y0, maxWidth) {
    let x = x0;
    let y = y0;
    const rowH = 16;
    for (const e of entries) {
      const w = 22 + 7 * String(e.label).length + 12;
      if (x + w > x0 + maxWidth && x > x0) {
        x = x0;
        y += rowH;
      }
      const g = el("g", { class: "legend-entry" });
      g.appendChild(el("line", {
        x1: x, y1: y - 4, x2: x + 16, y2: y - 4, stroke: e.color, "stroke-width": 2.5,
        "stroke-dasharray": e.dashed ? "4 3" : null,
      }));
      g.appendChild(el("text", { x: x + 21, y, class: "legend" }, e.label));
      svg.appendChild(g);
      x += w;
    }
    return y - y0 + rowH;
  }

  // A line chart. opts: {name, series: [{label, color, points: [[x, y]…], dashed?, faint?
  // (raw dots behind a summary: drawn light, not counted), muted? (context: drawn thin and
  // grey, counted, summed up in one legend entry),
  // legend? (false hides it)}], xLabel, yLabel, yMin?, yMax?, xMin?, width?, height?, empty?}.
  function lineChart(container, opts) {
    const width = opts.width || 560;
    const height = opts.height || 280;
    const series = (opts.series || []).filter((s) => s.points && s.points.length > 0);
    const total = series.filter((s) => !s.faint).reduce((n, s) => n + s.points.length, 0);
    if (total === 0) return emptySvg(container, opts.name, width, height, opts.empty || "no data yet");

    let xs = [], ys = [];
    for (const s of series) for (const [x, y] of s.points) {
      if (Number.isFinite(x) && Number.isFinite(y)) { xs.push(x); ys.push(y); }
    }
    if (xs.length === 0) return emptySvg(container, opts.name, width, height, opts.empty || "no data yet");
    let xlo = opts.xMin !== undefined ? opts.xMin : Math.min(...xs);
    let xhi = Math.max(...xs);
    let ylo = opts.yMin !== undefined ? opts.yMin : Math.min(...ys);
    let yhi = opts.yMax !== undefined ? opts.yMax : Math.max(...ys);
    const xt = niceTicks(xlo, xhi, 6);
    const yt = niceTicks(ylo, yhi, 5);
    if (opts.xMin === undefined) xlo = xt.lo;
    xhi = xt.hi;
    if (opts.yMin === undefined) ylo = yt.lo;
    if (opts.yMax === undefined) yhi = yt.hi;

    clear(container);
    const svg = el("svg", {
      viewBox: `0 0 ${width} ${height}`, class: "chart-svg", role: "img",
      "data-chart": opts.name, "data-points": total, "data-series": series.filter((s) => !s.faint).length,
      "aria-label": opts.name,
    });
    const legendEntries = series.filter((s) => s.legend !== false && !s.faint && !s.muted);
    const muted = series.filter((s) => s.muted).length;
    if (muted) legendEntries.push({ label: `${muted} other${muted > 1 ? "s" : ""}`, color: MUTED });
    // The legend goes on top (it wraps); the plot area starts below it.
    const left = 52, right = 14;
    const legendH = legendEntries.length ? legend(svg, legendEntries, left, 16, width - left - right) : 0;
    const top = 10 + legendH;
    const bottom = 38;
    const pw = width - left - right;
    const ph = height - top - bottom;
    const sx = (x) => left + ((x - xlo) / (xhi - xlo || 1)) * pw;
    const sy = (y) => top + ph - ((Math.min(Math.max(y, ylo), yhi) - ylo) / (yhi - ylo || 1)) * ph;

    const axes = el("g", { class: "axes" });
    for (const v of yt.ticks) {
      if (v < ylo - 1e-12 || v > yhi + 1e-12) continue;
      const y = sy(v);
      axes.appendChild(el("line", { x1: left, y1: y, x2: left + pw, y2: y, class: "gridline" }));
      axes.appendChild(el("text", { x: left - 6, y: y + 4, class: "tick", "text-anchor": "end" }, fmtTick(v, yt.step)));
    }
    for (const v of xt.ticks) {
      if (v < xlo - 1e-12 || v > xhi + 1e-12) continue;
      const x = sx(v);
      axes.appendChild(el("line", { x1: x, y1: top + ph, x2: x, y2: top + ph + 5, class: "axis" }));
      axes.appendChild(el("text", { x, y: top + ph + 17, class: "tick", "text-anchor": "middle" }, fmtTick(v, xt.step)));
    }
    axes.appendChild(el("line", { x1: left, y1: top, x2: left, y2: top + ph, class: "axis" }));
    axes.appendChild(el("line", { x1: left, y1: top + ph, x2: left + pw, y2: top + ph, class: "axis" }));
    if (opts.xLabel) axes.appendChild(el("text", { x: left + pw / 2, y: height - 4, class: "axis-label", "text-anchor": "middle" }, opts.xLabel));
    if (opts.yLabel) {
      axes.appendChild(el("text", {
        x: 12, y: top + ph / 2, class: "axis-label", "text-anchor": "middle",
        transform: `rotate(-90 12 ${top + ph / 2})`,
      }, opts.yLabel));
    }
    svg.appendChild(axes);

    // Context first, so that the highlighted series are drawn over it.
    const ordered = series.filter((s) => s.muted).concat(series.filter((s) => !s.muted));
    for (const s of ordered) {
      const pts = s.points.filter(([x, y]) => Number.isFinite(x) && Number.isFinite(y));
      const g = el("g", { class: s.faint ? "series faint" : s.muted ? "series muted" : "series", "data-series": s.label });
      g.appendChild(el("title", {}, s.label));
      if (pts.length === 1 || s.dotsOnly) {
        for (const [x, y] of pts) g.appendChild(el("circle", { cx: sx(x), cy: sy(y), r: s.faint ? 1.6 : 3, fill: s.color }));
      } else {
        const d = pts.map(([x, y], i) => `${i ? "L" : "M"}${sx(x).toFixed(1)},${sy(y).toFixed(1)}`).join("");
        g.appendChild(el("path", {
          d, fill: "none", stroke: s.muted ? MUTED : s.color, "stroke-width": s.faint || s.muted ? 1 : 2,
          "stroke-dasharray": s.dashed ? "5 4" : null, "stroke-linejoin": "round",
        }));
      }
      svg.appendChild(g);
    }
    container.appendChild(svg);
    return svg;
  }

  // A machine as a graph: states on a circle, one arrow per (from, to) pair labelled with its
  // transitions "input/output p". machine: the JSON of GET …/regions/{id}/machine.
  function machineGraph(container, machine, opts) {
    opts = opts || {};
    const width = opts.width || 760;
    const height = opts.height || 600;
    const transitions = (machine && Array.isArray(machine.transitions)) ? machine.transitions : [];
    let n = machine && Number.isInteger(machine.states) ? machine.states : 0;
    for (const t of transitions) n = Math.max(n, t.from + 1, t.to + 1);
    if (!machine || n === 0) {
      const svg = emptySvg(container, "machine", width, height, opts.empty || "no data yet");
      svg.setAttribute("data-states", 0);
      return svg;
    }
    clear(container);
    const svg = el("svg", {
      viewBox: `0 0 ${width} ${height}`, class: "chart-svg", role: "img",
      "data-chart": "machine", "data-points": transitions.length, "data-states": n,
      "aria-label": `machine of region ${machine.region}`,
    });
    const color = opts.color || "#4e79a7";
    const defs = el("defs");
    const marker = el("marker", {
      // Fixed size in user units: arrowheads must not grow with the line width (p).
      id: "arrow", viewBox: "0 0 10 10", refX: 9, refY: 5, markerWidth: 9, markerHeight: 9,
      markerUnits: "userSpaceOnUse", orient: "auto-start-reverse",
    });
    marker.appendChild(el("path", { d: "M0,0L10,5L0,10z", class: "arrowhead" }));
    defs.appendChild(marker);
    svg.appendChild(defs);

    // The graph on the left, the likeliest transitions listed on the right.
    const listW = 220;
    const gw = width - listW;
    const cx = gw / 2, cy = height / 2 + 10;
    // Leave room outside the circle for self-loops (about 3.5 node radii) and their labels.
    const outer = Math.min(gw, height - 30) / 2;
    let nodeR = 22;
    let R = outer - 3.6 * nodeR - 14;
    nodeR = Math.max(8, Math.min(22, (Math.PI * R) / Math.max(1, n) / 1.6));
    R = n === 1 ? 0 : outer - 3.6 * nodeR - 14;
    const pos = [];
    for (let i = 0; i < n; i++) {
      const a = -Math.PI / 2 + (2 * Math.PI * i) / n;
      pos.push([cx + R * Math.cos(a), cy + R * Math.sin(a), a]);
    }

    // Group parallel transitions so each (from, to) pair is one arrow.
    const groups = new Map();
    for (const t of transitions) {
      const key = `${t.from}>${t.to}`;
      if (!groups.has(key)) groups.set(key, []);
      groups.get(key).push(t);
    }
    // Beyond a dozen arrows the labels hide the graph: then hovering an arrow and the list
    // on the right tell the transitions.
    const labelAll = groups.size <= 12;
    const fmtP = (p) => (Number.isFinite(p) ? p.toFixed(2) : "?");
    const edges = el("g", { class: "edges" });
    const labels = el("g", { class: "edge-labels" });
    for (const ts of groups.values()) {
      ts.sort((a, b) => b.p - a.p);
      const { from, to } = ts[0];
      const pmax = ts[0].p;
      const sw = 0.8 + 2.6 * Math.max(0, Math.min(1, pmax));
      const text = ts.length <= 2
        ? ts.map((t) => `${t.input}/${t.output} ${fmtP(t.p)}`).join(", ")
        : `${ts[0].input}/${ts[0].output} ${fmtP(ts[0].p)} +${ts.length - 1}`;
      const full = ts.map((t) => `${t.from}→${t.to}: input ${t.input} / output ${t.output}, p ${fmtP(t.p)}`).join("\n");
      const g = el("g", { class: "edge" });
      g.appendChild(el("title", {}, full));
      let lx, ly;
      if (from === to) {
        // A self-loop: a small loop pointing away from the circle's centre.
        const [x, y, a] = pos[from];
        const ux = Math.cos(a), uy = Math.sin(a);
        const px = -uy, py = ux;
        const bx = x + ux * nodeR, by = y + uy * nodeR;
        const s = nodeR * 0.7;
        const x1 = bx + px * s * 0.6, y1 = by + py * s * 0.6;
        const x2 = bx - px * s * 0.6, y2 = by - py * s * 0.6;
        const c1x = x1 + ux * 3.2 * nodeR + px * nodeR, c1y = y1 + uy * 3.2 * nodeR + py * nodeR;
        const c2x = x2 + ux * 3.2 * nodeR - px * nodeR, c2y = y2 + uy * 3.2 * nodeR - py * nodeR;
        g.appendChild(el("path", {
          d: `M${x1},${y1}C${c1x},${c1y} ${c2x},${c2y} ${x2},${y2}`,
          fill: "none", stroke: color, "stroke-width": sw, "marker-end": "url(#arrow)", class: "edge-line",
        }));
        lx = x + ux * (nodeR + 2.6 * nodeR + 8);
        ly = y + uy * (nodeR + 2.6 * nodeR + 8) + 4;
      } else {
        const [x1, y1] = pos[from];
        const [x2, y2] = pos[to];
        const dx = x2 - x1, dy = y2 - y1;
        const len = Math.hypot(dx, dy) || 1;
        const ux = dx / len, uy = dy / len;
        // Bend every arrow to its right, so A→B and B→A do not overlap.
        const bend = Math.min(60, len * 0.18);
        const mx = (x1 + x2) / 2 + uy * bend, my = (y1 + y2) / 2 - ux * bend;
        const sx = x1 + ux * nodeR, sy = y1 + uy * nodeR;
        const ex = x2 - ux * (nodeR + 1), ey = y2 - uy * (nodeR + 1);
        g.appendChild(el("path", {
          d: `M${sx.toFixed(1)},${sy.toFixed(1)}Q${mx.toFixed(1)},${my.toFixed(1)} ${ex.toFixed(1)},${ey.toFixed(1)}`,
          fill: "none", stroke: color, "stroke-width": sw, "marker-end": "url(#arrow)", class: "edge-line",
        }));
        // The quadratic curve's midpoint.
        lx = 0.25 * sx + 0.5 * mx + 0.25 * ex;
        ly = 0.25 * sy + 0.5 * my + 0.25 * ey;
      }
      edges.appendChild(g);
      // Keep labels of loops at the edge inside the picture.
      lx = Math.max(45, Math.min(gw - 45, lx));
      ly = Math.max(30, Math.min(height - 6, ly));
      if (labelAll) {
        const lab = el("text", { x: lx.toFixed(1), y: ly.toFixed(1), class: "edge-label", "text-anchor": "middle" }, text);
        lab.appendChild(el("title", {}, full));
        labels.appendChild(lab);
      }
    }
    svg.appendChild(edges);

    const nodes = el("g", { class: "nodes" });
    for (let i = 0; i < n; i++) {
      const [x, y] = pos[i];
      const g = el("g", { class: "state", "data-state": i });
      g.appendChild(el("circle", { cx: x, cy: y, r: nodeR, class: "state-node", stroke: color }));
      g.appendChild(el("text", { x, y: y + 4, class: "state-label", "text-anchor": "middle" }, i));
      nodes.appendChild(g);
    }
    svg.appendChild(nodes);
    svg.appendChild(labels);

    const top = transitions.slice().sort((a, b) => b.p - a.p).slice(0, Math.min(20, Math.floor((height - 60) / 17)));
    const list = el("g", { class: "transition-list" });
    list.appendChild(el("text", { x: gw + 8, y: 40, class: "legend" }, "likeliest transitions"));
    top.forEach((t, i) => {
      list.appendChild(el("text", { x: gw + 8, y: 60 + 17 * i, class: "tick" },
        `${t.from} → ${t.to}   in ${t.input} / out ${t.output}   p ${fmtP(t.p)}`));
    });
    svg.appendChild(list);
    svg.appendChild(el("text", { x: 10, y: 18, class: "legend" },
      `${n} states, ${machine.inputs ?? "?"} input and ${machine.outputs ?? "?"} output symbols, ` +
      `${transitions.length} transitions` + (labelAll ? "" : " (hover an arrow for its labels)")));
    container.appendChild(svg);
    return svg;
  }


  // A sequential colour scale (light yellow → green → blue → dark purple, after viridis,
  // reversed so that "more" is darker): t in [0, 1] to "rgb(…)".
  const RAMP = [[253, 231, 37], [94, 201, 98], [33, 145, 140], [59, 82, 139], [68, 1, 84]];
  function rampColor(t) {
    const x = Math.max(0, Math.min(1, Number.isFinite(t) ? t : 0)) * (RAMP.length - 1);
    const i = Math.min(RAMP.length - 2, Math.floor(x));
    const f = x - i;
    const c = RAMP[i].map((v, k) => Math.round(v + f * (RAMP[i + 1][k] - v)));
    return `rgb(${c[0]}, ${c[1]}, ${c[2]})`;
  }
  const NO_DATA = "#d8dce1";

  // A heat map of rows × cols cells. opts: {name, rows, cols, value(r, c) → number|null,
  // region(r, c) → id (cells of one region are outlined together), title(r, c) → hover text,
  // lo, hi (the colour domain), rowLabel, colLabel, rowTicks: [[row, label]…],
  // colTicks: [[col (fractional), label]…], legend: text beside the colour bar, empty?}.
  // Every cell is a <rect class="cell" data-row data-col data-value fill>.
  function heatMap(container, opts) {
    const width = opts.width || 1100;
    const rows = opts.rows || 0;
    const cols = opts.cols || 0;
    const left = 62, right = 96, top = 14, bottom = 40;
    const cellH = Math.max(8, Math.min(26, 520 / Math.max(1, rows)));
    const height = top + bottom + rows * cellH;
    if (rows === 0 || cols === 0) return emptySvg(container, opts.name, width, 280, opts.empty || "no data yet");
    clear(container);
    const pw = width - left - right;
    const cw = pw / cols;
    const lo = Number.isFinite(opts.lo) ? opts.lo : 0;
    const hi = Number.isFinite(opts.hi) && opts.hi > lo ? opts.hi : lo + 1;
    const svg = el("svg", {
      viewBox: `0 0 ${width} ${height}`, class: "chart-svg", role: "img",
      "data-chart": opts.name, "data-points": rows * cols, "aria-label": opts.name,
    });
    const cells = el("g", { class: "cells" });
    for (let r = 0; r < rows; r++) {
      for (let c = 0; c < cols; c++) {
        const v = opts.value(r, c);
        const ok = typeof v === "number" && Number.isFinite(v);
        const rect = el("rect", {
          x: (left + c * cw).toFixed(2), y: (top + r * cellH).toFixed(2),
          width: (cw + 0.05).toFixed(2), height: (cellH + 0.05).toFixed(2),
          fill: ok ? rampColor((v - lo) / (hi - lo)) : NO_DATA,
          class: ok ? "cell" : "cell no-data", "data-row": r, "data-col": c,
          "data-value": ok ? +v.toPrecision(6) : null,
          "data-region": opts.region ? opts.region(r, c) : null,
        });
        if (opts.title) rect.appendChild(el("title", {}, opts.title(r, c)));
        cells.appendChild(rect);
      }
    }
    svg.appendChild(cells);
    // Region outlines: a line wherever two neighbouring cells belong to different regions.
    if (opts.region) {
      let d = "";
      for (let r = 0; r < rows; r++) {
        for (let c = 0; c < cols; c++) {
          const id = opts.region(r, c);
          const x = left + c * cw, y = top + r * cellH;
          if (c + 1 < cols && opts.region(r, c + 1) !== id) d += `M${(x + cw).toFixed(1)},${y.toFixed(1)}v${cellH.toFixed(1)}`;
          if (r + 1 < rows && opts.region(r + 1, c) !== id) d += `M${x.toFixed(1)},${(y + cellH).toFixed(1)}h${cw.toFixed(1)}`;
        }
      }
      if (d) svg.appendChild(el("path", { d, class: "region-outline", fill: "none" }));
    }
    const axes = el("g", { class: "axes" });
    for (const [r, label] of opts.rowTicks || []) {
      axes.appendChild(el("text", { x: left - 6, y: top + (r + 0.5) * cellH + 4, class: "tick", "text-anchor": "end" }, label));
    }
    for (const [c, label] of opts.colTicks || []) {
      const x = left + c * cw;
      axes.appendChild(el("line", { x1: x, y1: top + rows * cellH, x2: x, y2: top + rows * cellH + 5, class: "axis" }));
      axes.appendChild(el("text", { x, y: top + rows * cellH + 17, class: "tick", "text-anchor": "middle" }, label));
    }
    if (opts.colLabel) axes.appendChild(el("text", { x: left + pw / 2, y: height - 4, class: "axis-label", "text-anchor": "middle" }, opts.colLabel));
    if (opts.rowLabel) {
      const cy = top + (rows * cellH) / 2;
      axes.appendChild(el("text", { x: 12, y: cy, class: "axis-label", "text-anchor": "middle", transform: `rotate(-90 12 ${cy})` }, opts.rowLabel));
    }
    svg.appendChild(axes);
    // The colour bar on the right, low at the bottom.
    const barX = width - right + 18, barH = Math.min(200, rows * cellH), steps = 20;
    const bar = el("g", { class: "color-bar" });
    for (let k = 0; k < steps; k++) {
      bar.appendChild(el("rect", {
        x: barX, y: (top + barH - ((k + 1) * barH) / steps).toFixed(2), width: 14,
        height: (barH / steps + 0.05).toFixed(2), fill: rampColor((k + 0.5) / steps),
      }));
    }
    const fmt = (v) => (Math.abs(v) >= 100 || v === 0 ? String(Math.round(v)) : v.toPrecision(2));
    bar.appendChild(el("text", { x: barX + 19, y: top + 9, class: "tick" }, fmt(hi)));
    bar.appendChild(el("text", { x: barX + 19, y: top + barH, class: "tick" }, fmt(lo)));
    if (opts.legend) bar.appendChild(el("text", { x: barX, y: top + barH + 16, class: "tick" }, opts.legend));
    svg.appendChild(bar);
    container.appendChild(svg);
    return svg;
  }

  return { el, regionColor, niceTicks, fmtTick, lineChart, machineGraph, heatMap, rampColor, clear };
})();
