// lightnet web viewer: submit render jobs, watch their tiles arrive, inspect layers, the lighting
// network and its live queues. Plain JS against the /v1 API (docs/http-api.md); no dependencies.
"use strict";

const $ = (sel) => document.querySelector(sel);
const TERMINAL = new Set(["done", "failed", "cancelled"]);
const PHASES = ["session setup", "scene parsing", "lighting setup", "renderer setup", "render frame"];
const SVG = "http://www.w3.org/2000/svg";

const ui = {
  token: $("#token"), health: $("#health"), form: $("#submit-form"), submit: $("#submit"),
  formError: $("#form-error"), example: $("#scene-example"), file: $("#scene-file"),
  network: $("#network"), jobs: $("#jobs tbody"), title: $("#job-title"), state: $("#job-state"),
  cancel: $("#cancel"), bar: $("#progress-bar"), barText: $("#progress-text"), reason: $("#job-reason"), setup: $("#job-setup"),
  layers: $("#layers"), canvas: $("#image"), overlay: $("#overlay"), exposure: $("#exposure"),
  exposureOut: $("#exposure-out"), download: $("#download"), graph: $("#graph"),
  workers: $("#cluster-workers"), phases: $("#phases tbody"), cost: $("#cost tbody"), costSource: $("#cost-source"),
};

const view = {
  networks: new Map(),   // preset name -> graph {name, output, nodes}
  job: null,             // the selected job's record
  layer: "",             // "" is the beauty image
  stream: null,          // AbortController of the open event stream
  lastEventId: null,
  tiles: [],             // rectangles of tiles finished since the last image refresh
  tilesSeen: 0,          // tile events received for the selected job
  attempts: 0,           // attempt events received for the selected job
  imageTimer: null,
  imageBusy: false,
  imageAgain: false,
  blobUrl: null,
  unauthorized: false,   // the token was refused: polling waits for a new one
};

// ---- HTTP ---------------------------------------------------------------------------------

class ApiError extends Error {
  constructor(status, body) {
    super(describeError(status, body));
    this.status = status;
    this.body = body;
  }
}

function describeError(status, body) {
  if (!body || typeof body !== "object") return `HTTP ${status}`;
  let msg = body.message || body.detail || body.error || `HTTP ${status}`;
  if (typeof msg !== "string") msg = JSON.stringify(msg);
  if (status === 401) msg = "unauthorized: set the API token (top right)";
  const probs = (body.problems || []).map((p) => `  ${p.path}: ${p.message}`);
  return [msg, ...probs].join("\n");
}

function authHeaders(extra = {}) {
  const t = ui.token.value.trim();
  return t ? { ...extra, Authorization: `Bearer ${t}` } : extra;
}

async function api(path, opts = {}) {
  const res = await fetch(path, { ...opts, headers: authHeaders(opts.headers || {}) });
  const type = res.headers.get("content-type") || "";
  const body = type.includes("json") ? await res.json().catch(() => null) : null;
  if (res.status === 401) view.unauthorized = true;
  if (!res.ok) throw new ApiError(res.status, body);
  return body;
}

// ---- Server-Sent Events over fetch (EventSource cannot send the Authorization header) -------

async function followEvents(jobId, onEvent) {
  const ctrl = new AbortController();
  view.stream = ctrl;
  let backoff = 500;
  while (!ctrl.signal.aborted) {
    const headers = authHeaders({ Accept: "text/event-stream" });
    if (view.lastEventId) headers["Last-Event-ID"] = view.lastEventId;
    let ended = false;
    try {
      const res = await fetch(`/v1/jobs/${encodeURIComponent(jobId)}/events`, { headers, signal: ctrl.signal });
      if (!res.ok) throw new ApiError(res.status, await res.json().catch(() => null));
      backoff = 500;
      ended = await readSse(res.body, (ev) => {
        if (ev.id) view.lastEventId = ev.id;
        onEvent(ev);
      });
    } catch (err) {
      if (ctrl.signal.aborted) return;
      if (err instanceof ApiError && err.status < 500) { showReason(err.message); return; }
    }
    if (ended || ctrl.signal.aborted) return;
    // The connection dropped before the terminal event: resume after the last event seen.
    await new Promise((r) => setTimeout(r, backoff));
    backoff = Math.min(backoff * 2, 5000);
  }
}

// Parses an SSE byte stream; returns true when the server ended it after a terminal state event.
async function readSse(body, emit) {
  const reader = body.pipeThrough(new TextDecoderStream()).getReader();
  let buf = "", ev = { event: "message", data: [], id: null }, terminal = false;
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return terminal;
    buf += value;
    let nl;
    while ((nl = buf.search(/\r\n|\n|\r/)) >= 0) {
      const line = buf.slice(0, nl);
      buf = buf.slice(nl + (buf.startsWith("\r\n", nl) ? 2 : 1));
      if (line === "") {
        if (ev.data.length) {
          let data;
          try { data = JSON.parse(ev.data.join("\n")); } catch { data = ev.data.join("\n"); }
          if (ev.event === "state" && TERMINAL.has(data.state)) terminal = true;
          emit({ event: ev.event, id: ev.id, data });
        }
        ev = { event: "message", data: [], id: null };
        continue;
      }
      if (line.startsWith(":")) continue;  // keepalive comment
      const i = line.indexOf(":");
      const field = i < 0 ? line : line.slice(0, i);
      const val = i < 0 ? "" : line.slice(i + 1).replace(/^ /, "");
      if (field === "event") ev.event = val;
      else if (field === "data") ev.data.push(val);
      else if (field === "id") ev.id = val;
    }
  }
}

// ---- Loading the choices -------------------------------------------------------------------

async function loadChoices() {
  ui.formError.textContent = "";
  try {
    const [ex, nets] = await Promise.all([api("/v1/examples"), api("/v1/networks")]);
    fillSelect(ui.example, ex.examples.map((e) => [e.scene, `${e.name} (${e.width}×${e.height})`]));
    view.networks = new Map(nets.networks.map((n) => [n.name, n]));
    const first = ui.network.options.length === 0;
    fillSelect(ui.network, nets.networks.map((n) => [n.name, n.name]));
    if (first && view.networks.has("direct")) ui.network.value = "direct";
    if (!view.job) drawGraph(view.networks.get(ui.network.value), null);
  } catch (err) {
    ui.formError.textContent = err.message;
  }
}

function fillSelect(sel, options) {
  const keep = sel.value;
  sel.replaceChildren(...options.map(([value, text]) => new Option(text, value)));
  if (options.some(([v]) => v === keep)) sel.value = keep;
}

// ---- Submitting ------------------------------------------------------------------------------

// The scene file: the shallowest .yaml/.json, preferring one named scene.*; the other files are
// its meshes, each sent under its path relative to the scene's folder (the path the scene names).
async function uploadScene(files) {
  const list = [...files].map((f) => ({ f, path: (f.webkitRelativePath || f.name).split("/") }));
  if (list.some((x) => x.path.length > 1)) list.forEach((x) => x.path.shift());  // a folder: drop its name
  const scenes = list.filter((x) => /\.(ya?ml|json)$/i.test(x.f.name))
    .sort((a, b) => a.path.length - b.path.length || /^scene\./i.test(b.f.name) - /^scene\./i.test(a.f.name));
  if (!scenes.length) throw new Error("upload: choose the scene file (.yaml or .json) and the meshes it references");
  const main = scenes[0];
  const base = main.path.slice(0, -1).join("/");
  const form = new FormData();
  form.append("scene", main.f, main.f.name);
  for (const x of list) {
    if (x === main || /\.(ya?ml|json)$/i.test(x.f.name)) continue;
    const p = x.path.join("/");
    form.append("files", x.f, base && p.startsWith(base + "/") ? p.slice(base.length + 1) : p);
  }
  const stored = await api("/v1/scenes", { method: "POST", body: form });
  return stored.id;
}

function numberField(id) {
  const v = $(id).value.trim();
  return v === "" ? undefined : Number(v);
}

async function submit(ev) {
  ev.preventDefault();
  ui.formError.textContent = "";
  ui.submit.disabled = true;
  try {
    const src = ui.form.querySelector("input[name=scene-src]:checked").value;
    const scene = src === "example" ? ui.example.value
      : await uploadScene(src === "folder" ? $("#scene-folder").files : ui.file.files);
    if (!scene) throw new Error("scene: choose an example or upload a scene file");
    const body = {
      scene, network: ui.network.value, spp: numberField("#spp"), seed: numberField("#seed"),
      width: numberField("#width"), height: numberField("#height"), priority: numberField("#priority"),
      placement: $("#placement").value,
      aovs: true,  // keep every node's layer so the layer buttons work
    };
    const job = await api("/v1/jobs", {
      method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
    });
    await refreshJobs();
    selectJob(job.id, job);
  } catch (err) {
    ui.formError.textContent = err.message;
  } finally {
    ui.submit.disabled = false;
  }
}

// ---- Jobs list -------------------------------------------------------------------------------

async function refreshJobs() {
  if (view.unauthorized) return;
  try {
    const { jobs } = await api("/v1/jobs?limit=20");
    ui.jobs.replaceChildren(...jobs.map((j) => {
      const tr = document.createElement("tr");
      tr.dataset.job = j.id;
      tr.className = view.job && view.job.id === j.id ? "selected" : "";
      const net = typeof j.network === "string" ? j.network : (j.network && j.network.network) || "inline";
      for (const [text, cls] of [[j.id.replace(/^j-/, "").slice(0, 8), ""], [net, ""],
        [j.state, "state"], [`${j.tiles.done}/${j.tiles.total}`, "num"]]) {
        const td = document.createElement("td");
        td.textContent = text;
        if (cls) td.className = cls;
        tr.append(td);
      }
      tr.title = j.id;
      tr.addEventListener("click", () => selectJob(j.id));
      return tr;
    }));
  } catch (err) {
    if (err.status === 401) ui.formError.textContent = err.message;
  }
}

// ---- The selected job ------------------------------------------------------------------------

async function selectJob(id, record) {
  if (view.stream) view.stream.abort();
  view.stream = null;
  view.lastEventId = null;
  view.tiles = [];
  view.tilesSeen = 0;
  view.attempts = 0;
  view.layer = "";
  let job = record;
  try {
    job = await api(`/v1/jobs/${encodeURIComponent(id)}`);
  } catch (err) {
    if (!job) { showReason(err.message); return; }
  }
  view.job = job;
  for (const tr of ui.jobs.children) tr.classList.toggle("selected", tr.dataset.job === id);
  ui.title.textContent = job.id;
  ui.canvas.dataset.job = job.id;
  ui.canvas.dataset.final = "false";
  ui.canvas.dataset.tilesSeen = "0";
  ui.setup.textContent = "";
  sizeCanvas(job.width, job.height);
  showJob(job);
  if (job.tiles.done > 0 || job.state === "done") refreshImage();
  if (!TERMINAL.has(job.state)) followEvents(job.id, onJobEvent);
}

function onJobEvent({ event, data }) {
  const job = view.job;
  if (!job || !data || typeof data !== "object") return;
  if (event === "state") {
    job.state = data.state;
    job.reason = data.reason;
    if (data.tiles_total != null) job.tiles = { done: data.tiles_done, total: data.tiles_total };
    showJob(job);
    if (TERMINAL.has(data.state)) finishJob(job.id);
  } else if (event === "phase") {
    job.phases = { ...(job.phases || {}), [data.name]: data.seconds };
    showPhases(job);
  } else if (event === "setup") {
    // progress inside a node's lighting setup (photons shot, cache rounds), until the first tile
    const n = (x) => Number(x || 0).toLocaleString("en-US");
    ui.setup.textContent = `setup: ${data.stage} ${n(data.done)}/${n(data.total)} (node ${data.node})`;
  } else if (event === "tile") {
    ui.setup.textContent = "";
    job.tiles = { done: data.done, total: data.total };
    showProgress(job);
    view.tiles.push(data);
    ui.canvas.dataset.tilesSeen = String(++view.tilesSeen);
    drawOverlay();
    scheduleImage(300);
  } else if (event === "attempt") {
    // A second attempt means a coordinator died and another took the job over.
    if (++view.attempts > 1) showReason(`taken over by ${data.coordinator}: ${data.tiles_todo} tiles to go`);
  }
}

// A terminal state: reload the record (final phases, layers, request counts), then the image.
async function finishJob(id) {
  try {
    const job = await api(`/v1/jobs/${encodeURIComponent(id)}`);
    if (!view.job || view.job.id !== id) return;
    view.job = job;
    showJob(job);
  } catch (err) { /* keep what the events said */ }
  ui.setup.textContent = "";
  view.tiles = [];
  drawOverlay();
  if (view.job.state === "done") refreshImage();
  refreshJobs();
}

function showJob(job) {
  ui.state.textContent = job.state;
  ui.state.dataset.state = job.state;
  ui.cancel.hidden = TERMINAL.has(job.state);
  showReason(job.reason || "");
  showProgress(job);
  showPhases(job);
  showCost(job);
  showLayers(job);
  drawGraph(job, lastCluster);
}

function showReason(text) { ui.reason.textContent = text || ""; }

function showProgress(job) {
  const { done, total } = job.tiles || { done: 0, total: 0 };
  ui.bar.style.width = total ? `${(100 * done) / total}%` : "0";
  ui.barText.textContent = total ? `${done} / ${total} tiles` : job.state;
}

function showPhases(job) {
  const phases = job.phases || {};
  const names = [...PHASES.filter((p) => p in phases), ...Object.keys(phases).filter((p) => !PHASES.includes(p))];
  const rows = names.map((p) => [p, phases[p]]);
  if (job.finished && job.created) rows.push(["POST → finished", job.finished - job.created]);
  ui.phases.replaceChildren(...rows.map(([name, s]) => {
    const tr = document.createElement("tr");
    const a = document.createElement("td");
    const b = document.createElement("td");
    a.textContent = name;
    b.textContent = Number(s).toFixed(3);
    b.className = "num";
    tr.append(a, b);
    return tr;
  }));
}

// Each cluster node's measured cost (GET /v1/jobs/{id}: nodes[].cost), one row per node that has one.
function showCost(job) {
  const rows = (job.nodes || []).filter((n) => n.cost);
  const sources = new Set(rows.map((n) => n.cost.source));
  ui.costSource.textContent = rows.length ? `(${[...sources].join(", ")})` : "";
  ui.cost.replaceChildren(...rows.map((n) => {
    const c = n.cost;
    const tr = document.createElement("tr");
    tr.dataset.node = n.name;
    for (const [text, num] of [[n.name, false], [(c.cpu_s_per_request * 1e6).toFixed(2), true],
      [c.setup_s.toFixed(3), true], [`${c.bytes_in_per_request.toFixed(1)} · ${c.bytes_out_per_request.toFixed(1)}`, true],
      [(c.memory_bytes / 1048576).toFixed(1), true]]) {
      const td = document.createElement("td");
      td.textContent = text;
      if (num) td.className = "num";
      tr.append(td);
    }
    return tr;
  }));
}

function showLayers(job) {
  const names = ["", ...(job.layers || [])];
  if (!names.includes(view.layer)) view.layer = "";
  const have = [...ui.layers.children].map((b) => b.dataset.layer);
  if (have.join("\0") !== names.join("\0")) {
    ui.layers.replaceChildren(...names.map((name) => {
      const b = document.createElement("button");
      b.type = "button";
      b.setAttribute("role", "tab");
      b.dataset.layer = name;
      b.textContent = name || "image";
      b.title = name ? `the ${name} node's layer (?layer=${name})` : "the rendered image";
      b.addEventListener("click", () => { view.layer = name; showLayers(view.job); refreshImage(); });
      return b;
    }));
  }
  for (const b of ui.layers.children) b.setAttribute("aria-selected", String(b.dataset.layer === view.layer));
}

// ---- The image ------------------------------------------------------------------------------

function sizeCanvas(w, h) {
  for (const c of [ui.canvas, ui.overlay]) {
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
  }
  const ctx = ui.canvas.getContext("2d");
  ctx.fillStyle = "#000";
  ctx.fillRect(0, 0, w, h);
  // Small images are shown enlarged (pixelated); the canvas keeps its real resolution.
  const scale = Math.max(1, Math.floor(512 / Math.max(w, h)));
  for (const c of [ui.canvas, ui.overlay]) c.style.width = `${w * scale}px`;
}

function scheduleImage(ms) {
  if (view.imageTimer) return;
  view.imageTimer = setTimeout(() => { view.imageTimer = null; refreshImage(); }, ms);
}

async function refreshImage() {
  const job = view.job;
  if (!job) return;
  if (view.imageBusy) { view.imageAgain = true; return; }
  view.imageBusy = true;
  const final = job.state === "done";
  const layer = view.layer, exposure = ui.exposure.value;
  const q = new URLSearchParams({ exposure });
  if (layer) q.set("layer", layer);
  const pending = view.tiles.length;
  try {
    const res = await fetch(`/v1/jobs/${encodeURIComponent(job.id)}/image.png?${q}`, { headers: authHeaders() });
    if (!res.ok) throw new ApiError(res.status, await res.json().catch(() => null));
    const blob = await res.blob();
    // No colour conversion: the canvas holds exactly the PNG's sRGB bytes.
    const bmp = await createImageBitmap(blob, { colorSpaceConversion: "none", premultiplyAlpha: "none" });
    if (!view.job || view.job.id !== job.id) return;  // another job was selected meanwhile
    // A partial PNG of a large job comes shrunk (at most 1024 pixels a side): drawn at the job's
    // size, so the tile overlay's coordinates stay the image's.
    sizeCanvas(job.width, job.height);
    ui.canvas.getContext("2d").drawImage(bmp, 0, 0, job.width, job.height);
    view.tiles.splice(0, pending);  // these tiles are in the picture now
    drawOverlay();
    if (view.blobUrl) URL.revokeObjectURL(view.blobUrl);
    view.blobUrl = URL.createObjectURL(blob);
    ui.download.href = view.blobUrl;
    ui.download.download = `${job.id}${layer ? "-" + layer : ""}.png`;
    ui.download.hidden = false;
    ui.canvas.dataset.layer = layer;
    ui.canvas.dataset.exposure = exposure;
    ui.canvas.dataset.final = String(final && layer === view.layer && exposure === ui.exposure.value);
  } catch (err) {
    if (err instanceof ApiError) showReason(err.message);
  } finally {
    view.imageBusy = false;
    if (view.imageAgain) { view.imageAgain = false; refreshImage(); }
  }
}

// Outlines of tiles that finished after the picture on the canvas was fetched.
function drawOverlay() {
  const ctx = ui.overlay.getContext("2d");
  ctx.clearRect(0, 0, ui.overlay.width, ui.overlay.height);
  ctx.fillStyle = "rgba(90, 169, 230, 0.35)";
  ctx.strokeStyle = "rgba(240, 178, 74, 0.9)";
  ctx.lineWidth = 1;
  for (const t of view.tiles) {
    ctx.fillRect(t.x0, t.y0, t.x1 - t.x0, t.y1 - t.y0);
    ctx.strokeRect(t.x0 + 0.5, t.y0 + 0.5, t.x1 - t.x0 - 1, t.y1 - t.y0 - 1);
  }
}

// ---- The lighting network -------------------------------------------------------------------

let lastCluster = null;

async function refreshCluster() {
  if (view.unauthorized) { ui.workers.textContent = "(token needed)"; return; }
  try {
    lastCluster = await api("/v1/cluster");
    const w = lastCluster.workers || {};
    ui.workers.textContent = Object.entries(w).filter(([, v]) => v.length)
      .map(([k, v]) => `${v.length} ${k}`).join(" · ") || "no workers";
    const graph = view.job || view.networks.get(ui.network.value);
    if (graph) drawGraph(graph, lastCluster);
  } catch (err) {
    ui.workers.textContent = err.status === 401 ? "(token needed)" : "";
  }
}

function sessionNodes(graph, cluster) {
  if (!cluster || !graph || !graph.id || TERMINAL.has(graph.state)) return new Map();
  const s = (cluster.sessions || []).find((x) => x.job === graph.id || (graph.session && x.session === graph.session));
  return new Map(((s && s.nodes) || []).map((n) => [n.name, n]));
}

function fmtRate(x) {
  if (x >= 1e6) return `${(x / 1e6).toFixed(1)}M`;
  if (x >= 1e3) return `${(x / 1e3).toFixed(1)}k`;
  return `${Math.round(x)}`;
}

const measure = document.createElement("canvas").getContext("2d");
function textWidth(text, px) {
  measure.font = `${px}px ${getComputedStyle(document.body).fontFamily}`;
  return measure.measureText(String(text)).width;
}

// Rows by longest path from a source node (inputs above their consumers), edges input -> consumer.
function drawGraph(graph, cluster) {
  const svg = ui.graph;
  if (!graph || !graph.nodes) { svg.replaceChildren(); return; }
  const nodes = graph.nodes;
  const byName = new Map(nodes.map((n) => [n.name, n]));
  const depth = new Map();
  const depthOf = (n, seen = new Set()) => {
    if (depth.has(n.name)) return depth.get(n.name);
    if (seen.has(n.name)) return 0;
    seen.add(n.name);
    const d = Math.max(-1, ...(n.inputs || []).filter((i) => byName.has(i)).map((i) => depthOf(byName.get(i), seen))) + 1;
    depth.set(n.name, d);
    return d;
  };
  nodes.forEach((n) => depthOf(n));
  const levels = [];
  for (const n of nodes) (levels[depth.get(n.name)] ||= []).push(n);
  // A placement: auto node shows where the job's session put it (nodes[].chosen) once it is chosen.
  const placed = (n) => n.chosen || n;
  const where = (n) => (n.chosen ? "auto: " : "") + (placed(n).placement === "cluster"
    ? `cluster ×${placed(n).replicas || 1}${placed(n).group ? " " + placed(n).group : ""}` : (placed(n).placement || "local"));
  // Boxes wide enough for the longest name + placement tag, op, and stats line.
  const W = Math.ceil(Math.max(124, ...nodes.map((n) => Math.max(
    textWidth(n.name, 12) + textWidth(where(n), 10) + 20, textWidth(n.op, 10) + 14,
    textWidth("queue 000 · 00 in flight", 10) + 14))));
  const H = 64, GX = 14, GY = 30, PAD = 6;
  // Edges that skip a level run in lanes beside the nodes instead of behind them.
  const skips = nodes.flatMap((n) => (n.inputs || []).filter((i) => byName.has(i) && depth.get(n.name) - depth.get(i) > 1)
    .map((i) => [i, n.name]));
  const LANE = 7, lanes = Math.min(skips.length, 4) * LANE;
  const across = Math.max(...levels.map((l) => l.length));
  const inner = across * W + (across - 1) * GX;
  const width = PAD * 2 + inner + 2 * lanes;
  const height = PAD * 2 + levels.length * H + (levels.length - 1) * GY;
  const pos = new Map();
  levels.forEach((level, li) => level.forEach((n, i) => {
    const off = ((across - level.length) * (W + GX)) / 2;
    pos.set(n.name, { x: PAD + lanes + off + i * (W + GX), y: PAD + li * (H + GY) });
  }));
  svg.setAttribute("viewBox", `0 0 ${width} ${height}`);
  // Fill the panel's width, but never enlarge the text past 1.15x (small networks stay small).
  const avail = svg.parentElement.clientWidth - 24 || width;
  const scale = Math.min(1.15, avail / width);
  svg.style.width = `${Math.round(width * scale)}px`;
  svg.style.height = `${Math.round(height * scale)}px`;
  const el = (tag, attrs, text) => {
    const e = document.createElementNS(SVG, tag);
    for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
    if (text != null) e.textContent = text;
    return e;
  };
  const live = sessionNodes(graph, cluster);
  const defs = el("defs", {});
  const marker = el("marker", { id: "arrow", viewBox: "0 0 8 8", refX: 8, refY: 4, markerWidth: 7, markerHeight: 7, orient: "auto" });
  marker.append(el("path", { d: "M0,0 L8,4 L0,8 z", fill: "#59606e" }));
  defs.append(marker);
  const parts = [];
  let laneL = 0, laneR = 0;
  for (const n of nodes) {
    for (const i of n.inputs || []) {
      const a = pos.get(i), b = pos.get(n.name);
      if (!a || !b) continue;
      const x1 = a.x + W / 2, y1 = a.y + H, x2 = b.x + W / 2, y2 = b.y;
      let d;
      if (depth.get(n.name) - depth.get(i) > 1) {
        const left = x1 < width / 2 - 1 || (Math.abs(x1 - width / 2) <= 1 && laneL <= laneR);
        const k = left ? laneL++ : laneR++;
        const lx = left ? PAD + lanes - LANE * (1 + (k % 4)) + LANE / 2 : width - PAD - lanes + LANE * (1 + (k % 4)) - LANE / 2;
        const ya = y1 + GY / 2, yb = y2 - GY / 2;
        d = `M${x1},${y1} C${x1},${ya} ${lx},${y1} ${lx},${ya + GY / 2} L${lx},${yb - GY / 2} C${lx},${y2} ${x2},${yb} ${x2},${y2}`;
      } else {
        const my = (y1 + y2) / 2;
        d = `M${x1},${y1} C${x1},${my} ${x2},${my} ${x2},${y2}`;
      }
      parts.push(el("path", { class: "edge", d, "marker-end": "url(#arrow)" }));
    }
  }
  for (const n of nodes) {
    const p = pos.get(n.name);
    const st = live.get(n.name);
    const cls = ["node", placed(n).placement === "cluster" ? "cluster" : "", n.name === graph.output ? "output" : "",
      st && (st.stream_length > 0 || st.requests_per_s > 0) ? "busy" : ""].filter(Boolean).join(" ");
    const g = el("g", { class: cls, transform: `translate(${p.x},${p.y})`, "data-node": n.name });
    g.append(el("rect", { width: W, height: H }));
    g.append(el("text", { x: 7, y: 15 }, n.name));
    g.append(el("text", { x: W - 6, y: 15, class: "op", "text-anchor": "end" }, where(n)));
    g.append(el("text", { x: 7, y: 28, class: "op" }, n.op));
    let lines = [];
    if (st) {
      lines = [`queue ${st.stream_length} · ${st.in_flight ?? st.pending} in flight`,
        `${fmtRate(st.requests_per_s || 0)} req/s`];
    } else if (n.requests) {
      lines = [`${fmtRate(n.requests)} requests`];
    } else if (!["cluster", "auto"].includes(placed(n).placement)) {
      lines = ["in the renderer"];
    }
    lines.forEach((line, k) => g.append(el("text", { x: 7, y: 42 + 12 * k, class: st ? "stats live" : "stats",
      "data-stat": n.name }, line)));
    g.append(el("title", {}, `${n.name}: ${n.op}\ninputs: ${(n.inputs || []).join(", ") || "none"}\n` +
      `params: ${JSON.stringify(n.params || {})}`));
    parts.push(g);
  }
  svg.replaceChildren(defs, ...parts);
}

// ---- Health ---------------------------------------------------------------------------------

async function refreshHealth() {
  try {
    const res = await fetch("/readyz");
    ui.health.textContent = res.ok ? "ready" : "Redis unavailable";
    ui.health.className = `pill ${res.ok ? "ok" : "bad"}`;
  } catch {
    ui.health.textContent = "coordinator unreachable";
    ui.health.className = "pill bad";
  }
}

// ---- Wiring -----------------------------------------------------------------------------------

ui.form.addEventListener("submit", submit);
ui.network.addEventListener("change", () => { if (!view.job) drawGraph(view.networks.get(ui.network.value), lastCluster); });
ui.file.addEventListener("change", () => { ui.form.querySelector("input[value=upload]").checked = true; });
$("#scene-folder").addEventListener("change", () => { ui.form.querySelector("input[value=folder]").checked = true; });
ui.example.addEventListener("change", () => { ui.form.querySelector("input[value=example]").checked = true; });
ui.exposure.addEventListener("input", () => { ui.exposureOut.textContent = ui.exposure.value; });
ui.exposure.addEventListener("change", () => refreshImage());
$("#refresh-jobs").addEventListener("click", refreshJobs);
ui.cancel.addEventListener("click", async () => {
  if (!view.job) return;
  try { await api(`/v1/jobs/${encodeURIComponent(view.job.id)}`, { method: "DELETE" }); }
  catch (err) { showReason(err.message); }
});
ui.token.value = localStorage.getItem("lightnet-token") || "";
ui.token.addEventListener("change", () => {
  localStorage.setItem("lightnet-token", ui.token.value.trim());
  view.unauthorized = false;
  loadChoices();
  refreshJobs();
});

loadChoices();
refreshJobs();
refreshHealth();
refreshCluster();
setInterval(refreshCluster, 1000);
setInterval(refreshJobs, 3000);
setInterval(refreshHealth, 5000);
