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
  const MAX_QUEUE_SAMPLES = 300;
  // Charts that are not per region use colours outside the region palette.
  const MODEL_COLOR = "#2b6cb0";
  const BASELINE_COLOR = "#8a8f98";

  const params = new URLSearchParams(location.search);
  const token = takeToken();
  let scene = params.get("scene") || "default";
  let selectedRegion = parseRegion(params.get("region"));
  let machineKey = null;
  let queueSamples = [];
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
    v.forEach((e, i) => {
      if (Number.isFinite(e.nrmse_step)) model.push([i + 1, e.nrmse_step]);
      if (Number.isFinite(e.persistence_step)) persistence.push([i + 1, e.persistence_step]);
    });
    const series = [
      { label: "model (raw)", color: MODEL_COLOR, points: model, faint: true, dotsOnly: true },
      { label: "persistence (raw)", color: BASELINE_COLOR, points: persistence, faint: true, dotsOnly: true },
      { label: `model, mean of ${WINDOW_V}`, color: MODEL_COLOR, points: runningMean(model, WINDOW_V) },
      { label: `persistence, mean of ${WINDOW_V}`, color: BASELINE_COLOR, points: runningMean(persistence, WINDOW_V), dashed: true },
    ];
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
    const item = (r) => {
      const li = document.createElement("li");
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
      li.appendChild(b);
      const kids = (r.children || []).map((c) => byId.get(c)).filter(Boolean);
      if (kids.length) {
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
  }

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
    const [scenes, view, regions, history] = await Promise.allSettled([
      api("/v1/scenes"),
      api(scenePath()),
      api(`${scenePath()}/regions`),
      api(`${scenePath()}/metrics/history`),
    ]);
    const value = (r) => (r.status === "fulfilled" ? r.value : null);
    const errors = [scenes, view, regions, history].filter((r) => r.status === "rejected").map((r) => r.reason);
    renderScenes(value(scenes));
    const v = value(view);
    const rg = value(regions);
    const h = value(history);
    renderTiles(v, rg, h);
    renderNormError(h, rg);
    renderActionFrequencies(h);
    renderValidation(h);
    renderTraining(h, v);
    const region = chooseRegion(rg);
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
  if (token) $("footer-token").textContent = "Authenticated with the token given in the URL.";
  loop();
})();
