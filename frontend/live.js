// Live traces: a ring of typed arrays per trace, redrawn with Plotly.react at most
// MAX_RENDER_HZ times a second (never extendTraces on growing arrays). The operator can pause
// the redraws (frames are still taken in), zoom or pan a plot (it stops following the moving
// window until "Follow" or a double click), and choose the window's length.
//
// The axes hold still while the traces move: x is the time before the latest sample (ticks
// -15 ... 0 s; the run time of 0 is shown beside the controls) and a y range changes only in
// round steps, when the data leaves it or shrinks well inside it. Plotly keeps a measurement
// of every tick label it has drawn (text and position, up to 10,000, then it starts again):
// labels sliding with run time would fill that cache every half a minute, and the page's
// heap would swing by several MiB with it.
import { compensating } from "./compensators.js";

export const WINDOWS_S = [5, 15, 60];  // window lengths the operator can choose
export const DEFAULT_WINDOW_S = 15;
export const MAX_RENDER_HZ = 10;       // redraws per second at most (never more than the frame rate)
const LOCUS_WINDOW_S = 2;             // the force-against-position plot's window
const NOMINAL_FRAME_HZ = 25;           // the server's frame rate (settings.frame_hz)
const MAX_POINTS = 1200;               // points per trace given to Plotly (min/max decimated: 2 per pixel)
const RECONNECT_MIN_MS = 500;          // first retry after the stream drops; doubles up to
const RECONNECT_MAX_MS = 8000;
const SILENT_MS = 5000;                // an open stream without frames this long is reconnected

export class Ring {
  constructor(capacity) {
    this.t = new Float64Array(capacity);
    this.v = new Float64Array(capacity);
    this.capacity = capacity;
    this.clear();
  }
  clear() { this.start = 0; this.length = 0; }
  at(i) { return (this.start + i) % this.capacity; }
  last() { return this.length ? this.t[this.at(this.length - 1)] : 0; }
  push(t, v) {
    const i = this.at(this.length);
    this.t[i] = t; this.v[i] = v;
    if (this.length < this.capacity) this.length++;
    else this.start = (this.start + 1) % this.capacity;
  }
  dropBefore(tMin) {
    while (this.length && this.t[this.start] < tMin) {
      this.start = (this.start + 1) % this.capacity;
      this.length--;
    }
  }
  // First logical index whose time is >= t (the times are in order).
  lowerBound(t) {
    let lo = 0, hi = this.length;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (this.t[this.at(mid)] < t) lo = mid + 1; else hi = mid;
    }
    return lo;
  }
  // Fresh arrays of the points in [t0, t1] (one beyond each end, so lines reach the edges),
  // min/max decimated to at most maxPoints, times less origin: what Plotly is given.
  window(t0, t1, origin = 0, maxPoints = MAX_POINTS) {
    const i0 = Math.max(0, this.lowerBound(t0) - 1), i1 = Math.min(this.length, this.lowerBound(t1) + 1);
    const n = Math.max(0, i1 - i0);
    if (n <= maxPoints) {
      const x = new Float64Array(n), y = new Float64Array(n);
      for (let k = 0; k < n; k++) { const j = this.at(i0 + k); x[k] = this.t[j] - origin; y[k] = this.v[j]; }
      return { x, y };
    }
    const group = Math.ceil(n / Math.floor(maxPoints / 2));
    const groups = Math.ceil(n / group);
    const x = new Float64Array(2 * groups), y = new Float64Array(2 * groups);
    for (let g = 0; g < groups; g++) {
      let lo = -1, hi = -1;
      for (let k = i0 + g * group; k < Math.min(i1, i0 + (g + 1) * group); k++) {
        const j = this.at(k);
        if (lo < 0 || this.v[j] < this.v[lo]) lo = j;
        if (hi < 0 || this.v[j] > this.v[hi]) hi = j;
      }
      const [a, b] = this.t[lo] <= this.t[hi] ? [lo, hi] : [hi, lo];  // in time order
      x[2 * g] = this.t[a] - origin; y[2 * g] = this.v[a];
      x[2 * g + 1] = this.t[b] - origin; y[2 * g + 1] = this.v[b];
    }
    return { x, y };
  }
}

// A y range that holds still: the data's extent [lo, hi] widened to round steps; the current
// range is kept while the data fits in it and fills at least FILL of it.
const FILL = 0.4;
function steadyRange(current, lo, hi) {
  if (!(hi >= lo)) return current || [-1, 1];  // no data yet
  if (current && lo >= current[0] && hi <= current[1] && hi - lo >= FILL * (current[1] - current[0])) return current;
  const pad = 0.05 * (hi - lo) || 0.05 * Math.abs(hi) || 1;
  const step = roundStep((hi - lo + 2 * pad) / 4);
  return [Math.floor((lo - pad) / step) * step, Math.ceil((hi + pad) / step) * step];
}

// The least of 1, 2 or 5 times a power of ten that is at least x (x > 0).
function roundStep(x) {
  const power = 10 ** Math.floor(Math.log10(x));
  return [1, 2, 5, 10].find((m) => m * power >= x * (1 - 1e-9)) * power;
}

function extent(traces) {
  let lo = Infinity, hi = -Infinity;
  for (const { y } of traces) for (const v of y) { if (v < lo) lo = v; if (v > hi) hi = v; }
  return [lo, hi];
}

// scattergl for long windows on a real GPU; under a software renderer (SwiftShader,
// llvmpipe: headless test browsers, remote desktops) WebGL costs more CPU than SVG of the
// already decimated points, and the CPU is the simulated bench's. ?gl=1 / ?gl=0 force it.
function webglKind() {
  const forced = new URLSearchParams(location.search).get("gl");
  if (forced === "1") return "scattergl";
  if (forced === "0") return "scatter";
  try {
    const gl = document.createElement("canvas").getContext("webgl");
    if (!gl) return "scatter";
    const info = gl.getExtension("WEBGL_debug_renderer_info");
    const renderer = info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : "";
    gl.getExtension("WEBGL_lose_context")?.loseContext();
    return /swiftshader|llvmpipe|software/i.test(renderer) ? "scatter" : "scattergl";
  } catch { return "scatter"; }
}
export const TRACE_TYPE = webglKind();

// Plot definitions: div id, title, y axis label (and y2 for a second axis), traces
// [channel, label, axis, "compensated" for a trace shown only while a compensator is on]; force_error_n is the server's, from every sample of the loop.
export const LIVE_PLOTS = [
  // The drive (the reference the loop follows) shows only while a compensator is on.
  { id: "plot-force", title: "Force", y: "force (N)", channels: [["force_ref_n", "force reference"], ["force_n", "force"], ["drive_n", "drive", undefined, "compensated"]] },
  { id: "plot-error", title: "Force error", y: "reference − force (N)", channels: [["force_error_n", "force error"]] },
  { id: "plot-valve", title: "Valve", y: "volts (V)", channels: [["command_v", "command"], ["spool_v", "spool"]], band: true },
  { id: "plot-position", title: "Test article", y: "position (mm)", y2: "estimated speed (mm/s)", channels: [["test_position_mm", "position"], ["test_velocity_est_mm_s", "estimated speed", "y2"]] },
  { id: "plot-pressure", title: "Chamber pressures", y: "pressure (MPa)", channels: [["pressure_a_mpa", "chamber A"], ["pressure_b_mpa", "chamber B"]] },
];
export const LIVE_CHANNELS = LIVE_PLOTS.flatMap((p) => p.channels.map((c) => c[0]));

export function baseLayout(title, xTitle, yTitle) {
  return {
    title: { text: title, font: { size: 14 } },
    margin: { l: 60, r: 10, t: 30, b: 40 },
    xaxis: { title: { text: xTitle } },
    yaxis: { title: { text: yTitle } },
    legend: { orientation: "h", y: -0.25 },
    uirevision: title,
  };
}

const $ = (id) => document.getElementById(id);

// The stream's rows are the worker's ticks, idle or not, so the plots show the bench before
// it is armed and run on through a run's start and end; the run time is shown beside them.
export class LiveView {
  constructor({ onFrame, onDown, buckets = 5 }) {
    this.onFrame = onFrame;   // every frame, after its rows are taken in
    this.onDown = onDown;     // the stream dropped
    this.buckets = buckets;
    // Enough for the longest window at the nominal frame rate, a min and a max per bucket, with room for bursts.
    const capacity = Math.ceil(Math.max(...WINDOWS_S) * NOMINAL_FRAME_HZ * buckets * 2 * 1.5);
    this.rings = Object.fromEntries(LIVE_CHANNELS.map((c) => [c, new Ring(capacity)]));
    this.windowS = DEFAULT_WINDOW_S;
    this.follow = Object.fromEntries(LIVE_PLOTS.map((p) => [p.id, true]));  // false while zoomed
    this.origin = {};                      // per plot: the run time at x = 0 (held while zoomed)
    this.zooms = Object.fromEntries(LIVE_PLOTS.map((p) => [p.id, 0]));  // per plot: zooms ended
    this.yRanges = {};                     // per plot and y axis: the steady range last drawn
    this.tEnd = 0;                         // bench time of the latest sample drawn (s)
    // Force against position: each bucket's mid-range of both, paired (one point per bucket).
    const locusCapacity = Math.ceil(LOCUS_WINDOW_S * NOMINAL_FRAME_HZ * buckets * 1.5);
    this.locus = { position: new Ring(locusCapacity), force: new Ring(locusCapacity) };
    this.runStartS = null;                 // bench time of the run's first sample, while one goes on
    this.loadRun = false;                  // whether that run has a virtual load (the locus plot shows only then)
    this.compensated = false;              // whether a compensator is on (the drive trace shows only then)
    this.paused = false;
    this.lastTick = -1;
    this.dirty = false;
    this.frames = 0;
    this.saturationV = 10;
    this.socket = null;
    this.connected = false;
    this.down = false;                     // the stream dropped and no frame has come since
    this.retryMs = RECONNECT_MIN_MS;
    this.lastFrameAt = 0;
    this.stopped = false;
    this.lastRender = 0;
  }

  start() {
    this.stopped = false;
    this.wireControls();
    this.connect();
    const loop = (now) => {
      if (this.stopped) return;
      if (this.connected && now - this.lastFrameAt > SILENT_MS) this.socket.close();  // a stream gone silent
      if (this.dirty && !this.paused && now - this.lastRender >= 1000 / MAX_RENDER_HZ && this.visible()) {
        this.dirty = false;
        this.lastRender = now;
        this.render();
      }
      requestAnimationFrame(loop);
    };
    requestAnimationFrame(loop);
  }

  stop() {
    this.stopped = true;
    if (this.socket) this.socket.close();
  }

  // Only draw what can be seen: the plots' section is shown and the page is visible.
  visible() {
    const el = $(LIVE_PLOTS[0].id);
    return !document.hidden && !!el && el.offsetParent !== null;
  }

  // --- controls: pause, window, follow; zoom is Plotly's own ----------------------------

  wireControls() {
    const pause = $("live-pause"), windowSelect = $("live-window"), follow = $("live-follow");
    if (pause) pause.onclick = () => this.setPaused(!this.paused);
    if (windowSelect) {
      windowSelect.replaceChildren(...WINDOWS_S.map((s) => new Option(`${s} s`, String(s), false, s === this.windowS)));
      windowSelect.onchange = () => this.setWindow(Number(windowSelect.value));
    }
    if (follow) follow.onclick = () => this.followAll();
    this.showControls();
  }

  showControls() {
    const pause = $("live-pause"), follow = $("live-follow");
    if (pause) {
      pause.textContent = this.paused ? "Resume" : "Pause";
      pause.setAttribute("aria-pressed", String(this.paused));
    }
    if (follow) follow.disabled = Object.values(this.follow).every(Boolean);
  }

  setPaused(paused) {
    this.paused = paused;
    if (!paused) this.lastRender = 0;  // resume draws the latest at once
    this.showControls();
  }

  setWindow(seconds) {
    this.windowS = seconds;
    this.followAll();
  }

  followAll() {
    for (const id of Object.keys(this.follow)) this.startFollowing(id);
    this.dirty = true;
    this.lastRender = 0;
    this.showControls();
  }

  // The axes' uirevision changes when a zoom ends, so that Plotly drops the user's ranges
  // (following draws the same [-window, 0] each time, which Plotly would take for "unchanged").
  startFollowing(id) {
    if (!this.follow[id]) this.zooms[id]++;
    this.follow[id] = true;
  }

  // A user's zoom or pan stops that plot following; autoscale (double click) follows again.
  watchZoom(el, id) {
    if (el.dataset.zoomWatched) return;
    el.dataset.zoomWatched = "yes";
    el.on("plotly_relayout", (change) => {
      if (change["xaxis.autorange"]) this.startFollowing(id);
      else if ("xaxis.range[0]" in change || "xaxis.range" in change) this.follow[id] = false;
      else return;
      this.dirty = true;
      this.showControls();
    });
  }

  // --- the stream: reconnect with bounded backoff, a banner while it is down -------------

  connect() {
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const socket = new WebSocket(`${scheme}://${location.host}/api/v1/stream`);
    this.socket = socket;
    socket.onopen = () => {
      this.connected = true;
      this.lastFrameAt = performance.now();
      socket.send(JSON.stringify({ channels: LIVE_CHANNELS, buckets: this.buckets }));
    };
    socket.onmessage = (event) => {
      if (this.socket !== socket) return;
      const frame = JSON.parse(event.data);
      if (frame.type !== "frame") return;
      this.lastFrameAt = performance.now();
      if (this.down) this.streamUp();
      this.ingest(frame);
    };
    socket.onclose = () => {
      if (this.socket !== socket || this.stopped) return;
      this.connected = false;
      const delayMs = this.retryMs;
      this.retryMs = Math.min(RECONNECT_MAX_MS, 2 * this.retryMs);
      this.streamDown(delayMs);
      setTimeout(() => { if (!this.stopped) this.connect(); }, delayMs);
    };
  }

  streamDown(delayMs) {
    if (!this.down && this.onDown) this.onDown();
    this.down = true;
    const banner = $("stream-banner");
    if (!banner) return;
    banner.textContent = `Live data lost: reconnecting in ${(delayMs / 1000).toFixed(1)} s…`;
    banner.hidden = false;
  }

  streamUp() {
    this.down = false;
    this.retryMs = RECONNECT_MIN_MS;
    const banner = $("stream-banner");
    if (banner) { banner.hidden = true; banner.textContent = ""; }
  }

  // --- frames in, plots out ---------------------------------------------------------

  clear() {
    for (const ring of [...Object.values(this.rings), ...Object.values(this.locus)]) ring.clear();
    this.lastTick = -1;
    this.origin = {};
    this.dirty = true;
  }

  ingest(frame) {
    this.frames++;
    const run = frame.bench && frame.bench.run;
    this.runStartS = run ? run.first_tick * frame.period_s : null;
    this.loadRun = Boolean(run && run.virtual_load);  // the stream says whether the run has a virtual load
    this.compensated = compensating(frame.bench && frame.bench.controller);
    if (frame.buckets > 0 && frame.first_tick !== null) {
      if (frame.first_tick < this.lastTick) this.clear();   // ticks restarted
      const span = frame.last_tick - frame.first_tick + 1;
      for (let b = 0; b < frame.buckets; b++) {
        const t = (frame.first_tick + (b + 0.5) * span / frame.buckets) * frame.period_s;
        for (const name of LIVE_CHANNELS) {
          const c = frame.channels[name];
          if (!c) continue;
          this.rings[name].push(t, c.min[b]);
          if (c.max[b] !== c.min[b]) this.rings[name].push(t, c.max[b]);
        }
        this.pushLocus(t, frame.channels.test_position_mm, frame.channels.force_n, b);
      }
      this.lastTick = frame.last_tick;
      const tMin = frame.last_tick * frame.period_s - Math.max(...WINDOWS_S);
      for (const ring of [...Object.values(this.rings), ...Object.values(this.locus)]) ring.dropBefore(tMin);
      this.dirty = true;
    }
    if (this.onFrame) this.onFrame(frame);
  }

  // The extent (max - min) of a channel over its last `seconds` (NaN without samples).
  span(name, seconds) {
    const ring = this.rings[name];
    if (!ring || !ring.length) return NaN;
    let lo = Infinity, hi = -Infinity;
    for (let i = ring.lowerBound(ring.last() - seconds); i < ring.length; i++) {
      const v = ring.v[ring.at(i)];
      if (v < lo) lo = v;
      if (v > hi) hi = v;
    }
    return hi - lo;
  }

  pushLocus(t, position, force, b) {
    if (!position || !force) return;
    this.locus.position.push(t, (position.min[b] + position.max[b]) / 2);
    this.locus.force.push(t, (force.min[b] + force.max[b]) / 2);
  }

  // The last LOCUS_WINDOW_S of force against the test article's position (a virtual load's loop),
  // shown only while a run with a virtual load goes on.
  renderLocus() {
    const el = $("plot-live-load");
    if (!el) return;
    el.hidden = !this.loadRun;
    if (el.hidden) return;
    const { position, force } = this.locus;
    const i0 = position.lowerBound(this.tEnd - LOCUS_WINDOW_S);
    const x = [], y = [];
    for (let i = i0; i < position.length; i++) { x.push(position.v[position.at(i)]); y.push(force.v[force.at(i)]); }
    const layout = baseLayout(`Force against position (last ${LOCUS_WINDOW_S} s)`, "test-article position (mm)", "force (N)");
    Plotly.react(el, [{ type: TRACE_TYPE, mode: "lines", name: "force", x, y, line: { width: 1 } }], layout, { displaylogo: false, responsive: true });
  }

  render() {
    this.tEnd = Math.max(0, ...Object.values(this.rings).map((r) => r.last()));
    this.renderLocus();
    for (const plot of LIVE_PLOTS) {
      const el = $(plot.id);
      if (!el) continue;
      const zoomed = !this.follow[plot.id] && el.layout && el.layout.xaxis && el.layout.xaxis.range;
      if (!zoomed || !(plot.id in this.origin)) this.origin[plot.id] = this.tEnd;
      const origin = this.origin[plot.id];
      const range = zoomed ? el.layout.xaxis.range.slice() : [-this.windowS, 0];
      const data = plot.channels.filter((channel) => channel[3] !== "compensated" || this.compensated).map(([name, label, axis]) => {
        const { x, y } = this.rings[name].window(origin + range[0], origin + range[1], origin);
        return { type: TRACE_TYPE, mode: "lines", name: label, x, y, line: { width: 1 }, ...(axis ? { yaxis: axis } : {}) };
      });
      const layout = baseLayout(plot.title, "time (s), 0 = latest sample", plot.y);
      const uirevision = this.zooms[plot.id];
      Object.assign(layout.xaxis, { range, uirevision });
      Object.assign(layout.yaxis, { range: this.yRange(plot, "y", el, zoomed, data), uirevision });
      if (plot.y2) {
        layout.yaxis2 = { title: { text: plot.y2 }, overlaying: "y", side: "right", zeroline: false, showgrid: false, range: this.yRange(plot, "y2", el, zoomed, data), uirevision };
        layout.margin.r = 60;
      }
      if (plot.band) {
        const v = this.saturationV;
        layout.shapes = [v, -v].map((y) => ({ type: "line", xref: "paper", x0: 0, x1: 1, y0: y, y1: y, line: { color: "#c0392b", dash: "dash", width: 1 } }));
      }
      Plotly.react(el, data, layout, { displaylogo: false, responsive: true });
      this.watchZoom(el, plot.id);
    }
    const time = $("live-time");
    if (time) time.textContent = this.runStartS === null ? "–" : Math.max(0, this.tEnd - this.runStartS).toFixed(1);
  }

  // A plot's y range: the user's while zoomed, the saturation band's for the valve, else steady.
  yRange(plot, axis, el, zoomed, data) {
    const name = axis === "y" ? "yaxis" : "yaxis2";
    if (zoomed && el.layout[name] && el.layout[name].range) return el.layout[name].range.slice();
    if (plot.band && axis === "y") return [-1.2 * this.saturationV, 1.2 * this.saturationV];
    const key = `${plot.id}.${axis}`;
    const [lo, hi] = extent(data.filter((trace) => (trace.yaxis || "y") === axis));
    this.yRanges[key] = steadyRange(this.yRanges[key], lo, hi);
    return this.yRanges[key];
  }
}
