// The pushlearn dashboard: polls the service's JSON API every ~2 s and redraws.
//
// URL parameters: `scene` (default "default"), `region` (the machine to draw) and `token`
// (sent as `Authorization: Bearer` when the service has tokens configured; moved to the
// tab's sessionStorage on load).
"use strict";

(() => {
  const POLL_MS = 2000;
  const WINDOW_K = 20; // action-frequency window, as in the thesis's Fig. 35
  const WINDOW_V = 10; // running mean of the prequential validation error
  const WINDOW_MAP = 50; // "recent visits" on the action map: the last 50 trials learnt
  // Beyond this many regions the tree opens collapsed below depth 2 (the path to the
  // selected region stays open).
  const TREE_OPEN_LIMIT = 60;
  const MAX_QUEUE_SAMPLES = 300;
  // Charts that are not per region use colours outside the region palette.
  const MODEL_COLOR = "#2b6cb0";
  const BASELINE_COLOR = "#8a8f98";
  // The yardsticks: what an off-the-shelf regressor does on the same trials.
  const KNN_COLOR = "#c05621";
  const VELOCITY_COLOR = "#6b46c1";

  const params = new URLSearchParams(location.search);
  const token = takeToken();
  let scene = params.get("scene") || "default";
  let selectedRegion = parseRegion(params.get("region"));
  let machineKey = null;
  let queueSamples = [];
  // The action map: colour by what, at which trial count (null: follow the latest), the last
  // answer of the endpoint (so that the slider redraws without a request).
  const MAP_COLORS = ["recent", "visits", "reward", "error"];
  let mapColor = MAP_COLORS.includes(params.get("color")) ? params.get("color") : "recent";
  let mapTime = parsePositive(params.get("t"));
  let mapData = null;
  let mapError = null;
  // Collapsed regions of the tree; null until the user (or the URL) chose, then explicit.
  let collapsed = params.has("collapsed") ? parseIds(params.get("collapsed")) : null;
  const started = Date.now();

  const $ = (id) => document.getElementById(id);

  // The token comes in the URL once; keep it for this tab only and take it out of the address
  // bar (and so out of the history and of anything copied from there).
  function takeToken() {
    const KEY = "pushlearn.token";
    const given = params.get("token");
    try {
      if (given) {
        sessionStorage.setItem(KEY, given);
        params.delete("token");
        history.replaceState(null, "", `${location.pathname}${params.size ? "?" + params.toString() : ""}`);
        return given;
      }
      return sessionStorage.getItem(KEY);
    } catch (_) {
      return given; // storage unavailable: keep using the URL's token
    }
  }

  function parseRegion(v) {
    if (v === null || v === "") return null;
    const n = Number(v);
    return Number.isInteger(n) ? n : null;
  }

  function parsePositive(v) {
    const n = Number(v);
    return v !== null && v !== "" && Number.isInteger(n) && n > 0 ? n : null;
  }

  function parseIds(v) {
    return new Set((v || "").split(",").map(Number).filter((n) => Number.isInteger(n) && n >= 0));
  }

  function setParam(name, value) {
    if (value === null || value === undefined) params.delete(name);
    else params.set(name, String(value));
    history.replaceState(null, "", `${location.pathname}?${params.toString()}`);
  }

  class ApiError extends Error {
    constructor(status, code, message) {
      super(message);
      this.status = status;
      this.code = code;
    }
  }

  async function api(path) {
    const headers = { Accept: "application/json" };
    if (token) headers.Authorization = `Bearer ${token}`;
    const r = await fetch(path, { headers, cache: "no-store" });
    let body = null;
    try {
      body = await r.json();
    } catch (_) {
      body = null;
    }
    if (!r.ok) {
      const e = body && body.error;
      throw new ApiError(r.status, e ? e.code : null, e ? `${e.code}: ${e.message}` : `HTTP ${r.status}`);
    }
    return body;
  }

  const scenePath = () => `/v1/scenes/${encodeURIComponent(scene)}`;
  const fmt = (v, digits) => (typeof v === "number" && Number.isFinite(v) ? v.toFixed(digits) : "–");
  const text = (v) => (v === null || v === undefined ? "–" : String(v));

  // ---- summary tiles ------------------------------------------------------------------

  function renderTiles(view, regions, history) {
    const version = view ? view.model_version : history ? history.model_version : null;
    $("tile-model-version").textContent = text(version);
    $("tile-trials").textContent = text(view && view.trials);
    const learnt = view && view.trials_learnt !== undefined ? view.trials_learnt
      : history ? history.trials_learnt : regions ? regions.trials_learnt : null;
    $("tile-trials-learnt").textContent = text(learnt);
    $("tile-queue").textContent = text(view ? view.queue_pending : history && history.queue_pending);
    const leaves = view && view.regions !== undefined ? view.regions
      : regions ? regions.regions.filter((r) => r.leaf).length : null;
    $("tile-regions").textContent = text(leaves);
    $("tile-states").textContent = text(view && view.machine_states);
  }

  // ---- charts from metrics/history ----------------------------------------------------

  // With many regions a legend of all of them is unreadable: colour the `k` with the highest
  // score (ties: lower id) and draw the others as grey context.
  function highlight(series, score, k) {
    const ranked = series.map((s, i) => [score(s), i]).sort((a, b) => b[0] - a[0] || a[1] - b[1]);
    const keep = new Set(ranked.slice(0, k).map(([, i]) => i));
    return series.map((s, i) => (keep.has(i) ? s : { ...s, muted: true, legend: false }));
  }
  const MAX_HIGHLIGHTED = 8;
  const lastY = (s) => (s.points.length ? s.points[s.points.length - 1][1] : -Infinity);

  function renderNormError(history, regions) {
    const leaves = new Set(((regions && regions.regions) || []).filter((r) => r.leaf).map((r) => r.id));
    let series = ((history && history.norm_error_l) || []).map((s) => ({
      label: `region ${s.region}`,
      color: Charts.regionColor(s.region),
      points: s.points,
      region: s.region,
    }));
    // Active learning picks the leaf with the highest normErrorL: those are the ones to see.
    series = highlight(series, (s) => (leaves.size === 0 || leaves.has(s.region) ? lastY(s) : -Infinity), MAX_HIGHLIGHTED);
    Charts.lineChart($("chart-norm-error-l"), {
      name: "norm-error-l", series, xLabel: "trials learnt", yLabel: "normErrorL", yMin: 0,
    });
  }

  // Share of the last k learnt trials routed to each region, after each learnt trial.
  function actionFrequencies(actions, k) {
    const byRegion = new Map();
    const greedy = [];
    const counts = new Map();
    let greedyCount = 0;
    let anyMode = false;
    for (let i = 0; i < actions.length; i++) {
      const a = actions[i];
      counts.set(a.region, (counts.get(a.region) || 0) + 1);
      if (a.mode === "greedy") greedyCount++;
      if (a.mode) anyMode = true;
      if (i >= k) {
        const old = actions[i - k];
        counts.set(old.region, counts.get(old.region) - 1);
        if (old.mode === "greedy") greedyCount--;
      }
      const n = Math.min(i + 1, k);
      for (const [region, c] of counts) {
        if (!byRegion.has(region)) byRegion.set(region, []);
        const pts = byRegion.get(region);
        // A region that no longer receives trials (it split) ends at its first zero.
        if (c === 0) {
          if (pts.length && pts[pts.length - 1][1] !== 0) pts.push([i + 1, 0]);
          continue;
        }
        pts.push([i + 1, c / n]);
      }
      greedy.push([i + 1, greedyCount / n]);
    }
    return { byRegion, greedy: anyMode ? greedy : [] };
  }

  function renderActionFrequencies(history) {
    const actions = (history && history.actions) || [];
    const { byRegion, greedy } = actionFrequencies(actions, WINDOW_K);
    const series = highlight([...byRegion.entries()]
      .sort((a, b) => a[0] - b[0])
      .map(([region, points]) => ({ label: `region ${region}`, color: Charts.regionColor(region), points })),
    (s) => (s.points[s.points.length - 1][0] === actions.length ? lastY(s) : -Infinity), MAX_HIGHLIGHTED);
    if (greedy.length) series.push({ label: "greedy", color: BASELINE_COLOR, points: greedy, dashed: true });
    Charts.lineChart($("chart-action-frequencies"), {
      name: "action-frequencies", series, xLabel: "trials learnt",
      yLabel: `share of last ${WINDOW_K}`, yMin: 0, yMax: 1,
    });
  }

  function runningMean(values, w) {
    const out = [];
    let sum = 0;
    const window = [];
    for (const [x, y] of values) {
      window.push(y);
      sum += y;
      if (window.length > w) sum -= window.shift();
      out.push([x, sum / window.length]);
    }
    return out;
  }

  function renderValidation(history) {
    const v = (history && history.validation) || [];
    const model = [];
    const persistence = [];
    const knn = [];
    const velocity = [];
    v.forEach((e, i) => {
      if (Number.isFinite(e.nrmse_step)) model.push([i + 1, e.nrmse_step]);
      if (Number.isFinite(e.persistence_step)) persistence.push([i + 1, e.persistence_step]);
      if (Number.isFinite(e.knn_step)) knn.push([i + 1, e.knn_step]);
      if (Number.isFinite(e.velocity_step)) velocity.push([i + 1, e.velocity_step]);
    });
    const series = [
      { label: "model (raw)", color: MODEL_COLOR, points: model, faint: true, dotsOnly: true },
      { label: "persistence (raw)", color: BASELINE_COLOR, points: persistence, faint: true, dotsOnly: true },
      { label: `model, mean of ${WINDOW_V}`, color: MODEL_COLOR, points: runningMean(model, WINDOW_V) },
      { label: `persistence, mean of ${WINDOW_V}`, color: BASELINE_COLOR, points: runningMean(persistence, WINDOW_V), dashed: true },
    ];
    // Drawn only once the service reports them (older histories do not).
    if (velocity.length) {
      series.push({ label: `constant velocity, mean of ${WINDOW_V}`, color: VELOCITY_COLOR, points: runningMean(velocity, WINDOW_V), dashed: true });
    }
    if (knn.length) {
      series.push({ label: `k-NN reference (k = 10, newest 500 trials), mean of ${WINDOW_V}`, color: KNN_COLOR, points: runningMean(knn, WINDOW_V), dashed: true });
    }
    Charts.lineChart($("chart-validation"), {
      name: "validation", series, xLabel: "trials validated (arrival order)",
      yLabel: "one-step NRMSE", yMin: 0,
    });
  }

  function renderTraining(history, view) {
    // Oldest first, whatever order the service lists them in (it sends the newest first).
    const runs = ((history && history.training_runs) || []).slice()
      .sort((a, b) => (a.finished_ms || 0) - (b.finished_ms || 0));
    const ok = [];
    const failed = [];
    runs.forEach((r, i) => (r.outcome === "ok" ? ok : failed).push([i + 1, r.seconds]));
    Charts.lineChart($("chart-training-runs"), {
      name: "training-runs", height: 200, xLabel: "training run", yLabel: "seconds", yMin: 0, xMin: 0,
      series: [
        { label: "ok", color: "#59a14f", points: ok, dotsOnly: true },
        { label: "failed", color: "#e15759", points: failed, dotsOnly: true },
      ],
    });
    const depth = view ? view.queue_pending : history ? history.queue_pending : null;
    if (typeof depth === "number") {
      queueSamples.push([(Date.now() - started) / 1000, depth]);
      if (queueSamples.length > MAX_QUEUE_SAMPLES) queueSamples.shift();
    }
    Charts.lineChart($("chart-queue"), {
      name: "queue", height: 150, xLabel: "seconds since this page opened", yLabel: "queue",
      yMin: 0, series: [{ label: "queue pending", color: "#b07aa1", points: queueSamples, legend: false }],
    });
    const tbody = $("runs-table").querySelector("tbody");
    Charts.clear(tbody);
    for (const r of runs.slice(-10).reverse()) {
      const tr = document.createElement("tr");
      const when = Number.isFinite(r.finished_ms) ? new Date(r.finished_ms).toLocaleTimeString() : "–";
      for (const [value, cls] of [[when, ""], [r.outcome, r.outcome === "ok" ? "ok" : "bad"],
        [fmt(r.seconds, 2), "num"], [text(r.items), "num"], [text(r.model_version), "num"]]) {
        const td = document.createElement("td");
        td.textContent = value;
        if (cls) td.className = cls;
        if (cls === "bad" && r.message) td.title = r.message;
        tr.appendChild(td);
      }
      tbody.appendChild(tr);
    }
    if (!runs.length) {
      const tr = document.createElement("tr");
      const td = document.createElement("td");
      td.colSpan = 5;
      td.className = "empty";
      td.textContent = "no training runs yet";
      tr.appendChild(td);
      tbody.appendChild(tr);
    }
  }


  // ---- the action map -------------------------------------------------------------------

  // Start pose × push angle, each cell coloured by what `mapColor` says at trial `t`:
  // visits (all learnt trials up to t, or the last WINDOW_MAP of them), or the reward or
  // prequential error of the region the cell lies in, as of that region's last trial ≤ t.
  function mapState(data, t) {
    const rows = data.start_poses, cols = data.angle_bins;
    const lo = data.angle_min_deg, hi = data.angle_max_deg;
    const bin = (angle) => {
      const f = hi > lo ? (angle - lo) / (hi - lo) : 0;
      return Math.max(0, Math.min(cols - 1, Math.floor(f * cols)));
    };
    const all = new Float64Array(rows * cols);
    const recent = new Float64Array(rows * cols);
    let previous = 0;
    let total = 0;
    // The log is thinned with age: a logged trial stands for the trials since the last one.
    for (const [position, start, angle] of data.trials) {
      const weight = Math.max(1, position - previous);
      previous = position;
      if (position > t || start < 0 || start >= rows) continue;
      const k = start * cols + bin(angle);
      all[k] += weight;
      total += weight;
      if (position > t - WINDOW_MAP) recent[k] += Math.min(weight, position - (t - WINDOW_MAP));
    }
    const regions = new Map(data.regions.map((r) => [r.id, r]));
    const at = (region, field) => {
      const r = regions.get(region);
      if (!r) return null;
      if (t >= data.trials_learnt) return r[field];
      const k = field === "reward" ? 1 : 2;
      let v = null;
      for (const p of r.history) {
        if (p[0] > t) break;
        v = p[k];
      }
      return v;
    };
    return { rows, cols, all, recent, total, at, regions };
  }

  // The colour domain of reward and error: over every region's whole history, so that the
  // colours compare along the slider (the 95th percentile as the top, against outliers).
  function mapDomain(data, field) {
    const k = field === "reward" ? 1 : 2;
    const vs = [];
    for (const r of data.regions) {
      for (const p of r.history) if (Number.isFinite(p[k])) vs.push(p[k]);
      if (Number.isFinite(r[field])) vs.push(r[field]);
    }
    if (!vs.length) return [0, 1];
    vs.sort((a, b) => a - b);
    return [Math.min(0, vs[0]), vs[Math.min(vs.length - 1, Math.floor(0.95 * (vs.length - 1)))]];
  }

  function renderActionMap() {
    const box = $("chart-action-map");
    const slider = $("map-time");
    const data = mapData;
    $("map-color").value = mapColor;
    if (!data || !data.cells.length || !data.trials_learnt) {
      Charts.heatMap(box, { name: "action-map", rows: 0, cols: 0, empty: mapError || "no data yet" });
      slider.disabled = true;
      $("map-time-label").textContent = "–";
      return;
    }
    const n = data.trials_learnt;
    const t = mapTime === null ? n : Math.min(mapTime, n);
    slider.disabled = false;
    slider.min = 1;
    slider.max = n;
    slider.value = t;
    $("map-time-label").textContent = `${t} of ${n} trials`;
    const st = mapState(data, t);
    const region = (r, c) => data.cells[r][c];
    let value, lo = 0, hi, legend;
    if (mapColor === "visits" || mapColor === "recent") {
      const v = mapColor === "visits" ? st.all : st.recent;
      value = (r, c) => v[r * st.cols + c];
      hi = Math.max(1, ...v);
      legend = mapColor === "visits" ? "trials" : `of last ${WINDOW_MAP}`;
    } else {
      value = (r, c) => st.at(region(r, c), mapColor);
      [lo, hi] = mapDomain(data, mapColor);
      legend = mapColor === "reward" ? (data.reward_kind === "norm_error_l" ? "normErrorL" : "progress") : "NRMSE";
    }
    const angle = (c) => data.angle_min_deg + (c / st.cols) * (data.angle_max_deg - data.angle_min_deg);
    const colTicks = [];
    const every = Math.max(1, Math.round(st.cols / 6));
    for (let c = 0; c <= st.cols; c += every) colTicks.push([c, `${Math.round(angle(c))}°`]);
    const rowEvery = Math.max(1, Math.ceil(st.rows / 18));
    const rowTicks = [];
    for (let r = 0; r < st.rows; r += rowEvery) rowTicks.push([r, String(r)]);
    const svg = Charts.heatMap(box, {
      name: "action-map", rows: st.rows, cols: st.cols, value, region, lo, hi, legend,
      rowTicks, colTicks, rowLabel: "start pose", colLabel: "push angle",
      title: (r, c) => {
        const id = region(r, c);
        const k = r * st.cols + c;
        return `start pose ${r}, ${Math.round(angle(c))}–${Math.round(angle(c + 1))}°: region ${id}\n` +
          `visits ${st.all[k]} (last ${WINDOW_MAP}: ${st.recent[k]})\n` +
          `reward ${fmt(st.at(id, "reward"), 3)}, error ${fmt(st.at(id, "error"), 4)}`;
      },
    });
    svg.setAttribute("data-time", t);
    svg.setAttribute("data-visits", st.total);
    svg.setAttribute("data-color", mapColor);
  }

  $("map-color").addEventListener("change", (ev) => {
    mapColor = ev.target.value;
    setParam("color", mapColor);
    renderActionMap();
  });
  $("map-time").addEventListener("input", (ev) => {
    const v = Number(ev.target.value);
    // At the right end the map follows new trials again.
    mapTime = mapData && v >= mapData.trials_learnt ? null : v;
    setParam("t", mapTime);
    renderActionMap();
  });

  // ---- region tree ----------------------------------------------------------------------

  function chooseRegion(regions) {
    const list = (regions && regions.regions) || [];
    if (selectedRegion !== null && list.some((r) => r.id === selectedRegion)) return selectedRegion;
    // Default: the leaf with the largest trajectory machine, else the root.
    let best = null;
    for (const r of list) {
      if (r.leaf && r.states > 0 && (best === null || r.states > best.states)) best = r;
    }
    if (best) return best.id;
    return list.length ? list[0].id : null;
  }

  function renderTree(regions, current) {
    const box = $("region-tree");
    Charts.clear(box);
    const list = (regions && regions.regions) || [];
    box.setAttribute("data-chart", "region-tree");
    box.setAttribute("data-points", list.length);
    if (!list.length) {
      const p = document.createElement("p");
      p.className = "empty";
      p.textContent = "no data yet";
      box.appendChild(p);
      return;
    }
    const byId = new Map(list.map((r) => [r.id, r]));
    const shut = collapsedSet(list, byId, current);
    let shown = 0;
    const descendants = (r) => (r.children || []).reduce((n, c) => n + (byId.has(c) ? 1 + descendants(byId.get(c)) : 0), 0);
    const item = (r) => {
      shown++;
      const li = document.createElement("li");
      const row = document.createElement("div");
      row.className = "row";
      const kids = (r.children || []).map((c) => byId.get(c)).filter(Boolean);
      const isShut = kids.length > 0 && shut.has(r.id);
      if (kids.length) {
        const t = document.createElement("button");
        t.type = "button";
        t.className = "toggle";
        t.setAttribute("data-toggle", r.id);
        t.setAttribute("aria-expanded", String(!isShut));
        t.setAttribute("aria-label", `${isShut ? "expand" : "collapse"} region ${r.id}`);
        t.textContent = isShut ? "▸" : "▾";
        t.addEventListener("click", () => {
          const set = new Set(shut);
          if (set.has(r.id)) set.delete(r.id);
          else set.add(r.id);
          setCollapsed(set);
        });
        row.appendChild(t);
      } else {
        const pad = document.createElement("span");
        pad.className = "toggle-pad";
        row.appendChild(pad);
      }
      const b = document.createElement("button");
      b.type = "button";
      b.className = r.id === current ? "region selected" : "region";
      b.setAttribute("data-region", r.id);
      const sw = document.createElement("span");
      sw.className = "swatch";
      // A presentation attribute, not an inline style: the page's CSP forbids inline styles.
      const svg = Charts.el("svg", { width: 12, height: 12, viewBox: "0 0 12 12" });
      svg.appendChild(Charts.el("rect", { width: 12, height: 12, rx: 3, fill: Charts.regionColor(r.id) }));
      sw.appendChild(svg);
      b.appendChild(sw);
      const name = document.createElement("strong");
      name.textContent = `region ${r.id}`;
      b.appendChild(name);
      const facts = [
        `${r.trials} trials`,
        `nodes ${text(r.input_nodes)} in / ${text(r.output_nodes)} out`,
        `states ${text(r.states)} / ${text(r.concept_states)}`,
        `normErrorL ${fmt(r.norm_error_l, 3)}`,
      ];
      if (r.split) facts.push(`split m[${r.split.dim}] at ${fmt(r.split.threshold, 3)}`);
      if (r.machine_version !== null && r.machine_version !== undefined) facts.push(`v${r.machine_version}`);
      const span = document.createElement("span");
      span.className = "facts";
      span.textContent = facts.join(" · ");
      b.appendChild(span);
      if (r.stale) {
        const st = document.createElement("span");
        st.className = "stale";
        st.textContent = "retraining";
        b.appendChild(st);
      }
      b.addEventListener("click", () => {
        selectedRegion = r.id;
        setParam("region", r.id);
        machineKey = null;
        refresh();
      });
      row.appendChild(b);
      if (isShut) {
        const more = document.createElement("span");
        more.className = "hidden-count";
        more.textContent = `+${descendants(r)} regions`;
        row.appendChild(more);
      }
      li.appendChild(row);
      if (kids.length && !isShut) {
        const ul = document.createElement("ul");
        for (const k of kids) ul.appendChild(item(k));
        li.appendChild(ul);
      }
      return li;
    };
    const ul = document.createElement("ul");
    ul.className = "tree-root";
    for (const r of list.filter((r) => r.parent === null || !byId.has(r.parent))) ul.appendChild(item(r));
    box.appendChild(ul);
    box.setAttribute("data-shown", shown);
  }

  // The collapsed regions: the user's choice, else (for a big tree) every inner region below
  // depth 2 except those on the path to the selected region.
  function collapsedSet(list, byId, current) {
    if (collapsed !== null) return collapsed;
    const set = new Set();
    if (list.length <= TREE_OPEN_LIMIT) return set;
    const open = new Set();
    for (let r = byId.get(current); r; r = r.parent === null ? null : byId.get(r.parent)) open.add(r.id);
    for (const r of list) {
      if ((r.children || []).length && r.depth >= 2 && !open.has(r.id)) set.add(r.id);
    }
    return set;
  }

  let lastRegions = null;
  function setCollapsed(set) {
    collapsed = set;
    setParam("collapsed", [...set].sort((a, b) => a - b).join(","));
    renderTree(lastRegions, chooseRegion(lastRegions));
  }

  $("tree-expand").addEventListener("click", () => setCollapsed(new Set()));
  $("tree-collapse").addEventListener("click", () => {
    const list = (lastRegions && lastRegions.regions) || [];
    setCollapsed(new Set(list.filter((r) => (r.children || []).length && r.parent !== null).map((r) => r.id)));
  });

  // ---- the machine graph ----------------------------------------------------------------

  async function renderMachine(regions, region) {
    $("machine-region").textContent = text(region);
    const list = (regions && regions.regions) || [];
    const r = list.find((x) => x.id === region);
    const key = `${scene}/${region}/${r ? r.machine_version : "-"}/${regions ? regions.model_version : "-"}`;
    if (key === machineKey) return;
    const box = $("chart-machine");
    if (region === null) {
      Charts.machineGraph(box, null, { empty: "no data yet" });
      machineKey = key;
      return;
    }
    try {
      const m = await api(`${scenePath()}/regions/${region}/machine?format=json&kind=trajectory`);
      Charts.machineGraph(box, m, { color: Charts.regionColor(region) });
      machineKey = key;
    } catch (e) {
      const msg = e.code === "no_model" ? `no machine yet for region ${region}`
        : e.status === 404 ? `region ${region} does not exist` : `cannot load the machine: ${e.message}`;
      Charts.machineGraph(box, null, { empty: msg });
      // Retry at the next poll unless the answer is final for this version.
      machineKey = e.code === "no_model" || e.status === 404 ? key : null;
    }
  }

  // ---- scenes and polling ---------------------------------------------------------------

  function renderScenes(list) {
    const select = $("scene-select");
    const names = ((list && list.scenes) || []).map((s) => s.name);
    if (!names.includes(scene)) names.unshift(scene);
    const current = [...select.options].map((o) => o.value);
    if (current.join("\n") !== names.join("\n")) {
      Charts.clear(select);
      for (const n of names) {
        const o = document.createElement("option");
        o.value = n;
        o.textContent = n;
        select.appendChild(o);
      }
    }
    select.value = scene;
  }

  $("scene-select").addEventListener("change", (ev) => {
    scene = ev.target.value;
    selectedRegion = null;
    machineKey = null;
    queueSamples = [];
    mapData = null;
    mapTime = null;
    collapsed = null;
    setParam("t", null);
    setParam("collapsed", null);
    setParam("scene", scene);
    setParam("region", null);
    refresh();
  });

  function setStatus(message, isError) {
    const s = $("status");
    s.textContent = message;
    s.className = isError ? "status error" : "status";
  }

  let inFlight = null;
  async function refresh() {
    // One refresh at a time; a click during a poll waits for it, then redraws.
    while (inFlight) await inFlight;
    inFlight = poll();
    try {
      await inFlight;
    } finally {
      inFlight = null;
    }
  }

  async function poll() {
    const [scenes, view, regions, history, map] = await Promise.allSettled([
      api("/v1/scenes"),
      api(scenePath()),
      api(`${scenePath()}/regions`),
      api(`${scenePath()}/metrics/history`),
      api(`${scenePath()}/metrics/action-map`),
    ]);
    const value = (r) => (r.status === "fulfilled" ? r.value : null);
    // A scene without an action space (an object the simulator does not know) has no map;
    // that is not an error of the page.
    const noSpace = map.status === "rejected" && map.reason.code === "no_action_space";
    const errors = [scenes, view, regions, history, map]
      .filter((r) => r.status === "rejected" && !(r === map && noSpace)).map((r) => r.reason);
    mapData = value(map);
    mapError = noSpace ? "this scene has no action space to map" : null;
    renderScenes(value(scenes));
    const v = value(view);
    const rg = value(regions);
    const h = value(history);
    renderTiles(v, rg, h);
    renderNormError(h, rg);
    renderActionFrequencies(h);
    renderValidation(h);
    renderTraining(h, v);
    renderActionMap();
    const region = chooseRegion(rg);
    lastRegions = rg;
    renderTree(rg, region);
    await renderMachine(rg, region);
    if (errors.length) {
      const first = errors[0];
      const hint = first.status === 401 ? " (open the dashboard as /?token=TOKEN)" : "";
      setStatus(`${first.message}${hint}`, true);
    } else {
      setStatus(`updated ${new Date().toLocaleTimeString()}`, false);
    }
  }

  async function loop() {
    try {
      await refresh();
    } catch (e) {
      setStatus(`dashboard error: ${e.message}`, true);
    }
    setTimeout(loop, POLL_MS);
  }

  $("window-k").textContent = WINDOW_K;
  $("window-v").textContent = WINDOW_V;
  $("window-map").textContent = WINDOW_MAP;
  if (token) $("footer-token").textContent = "Authenticated with the token given in the URL.";
  loop();
})();
