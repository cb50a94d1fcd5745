// Live traces: a ring of typed arrays per trace, redrawn with Plotly.react at most once per
// received frame (throttled to the display), never extendTraces on growing arrays.

export const WINDOW_S = 15;          // the fixed time window shown
export const MAX_RENDER_HZ = 10;     // redraws per second at most (never more than the frame rate)
const CAPACITY = 16384;              // points per trace ring (min and max per bucket)

export class Ring {
  constructor(capacity = CAPACITY) {
    this.t = new Float64Array(capacity);
    this.v = new Float64Array(capacity);
    this.capacity = capacity;
    this.clear();
  }
  clear() { this.start = 0; this.length = 0; }
  push(t, v) {
    const i = (this.start + this.length) % this.capacity;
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
  // Contiguous copies, oldest first (what Plotly is given).
  arrays() {
    const x = new Float64Array(this.length), y = new Float64Array(this.length);
    const first = Math.min(this.length, this.capacity - this.start);
    x.set(this.t.subarray(this.start, this.start + first)); y.set(this.v.subarray(this.start, this.start + first));
    if (first < this.length) {
      x.set(this.t.subarray(0, this.length - first), first); y.set(this.v.subarray(0, this.length - first), first);
    }
    return { x, y };
  }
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

// Plot definitions: div id, title, y axis label, channels (name, label).
export const LIVE_PLOTS = [
  { id: "plot-force", title: "Force", y: "force (N)", channels: [["force_ref_n", "force reference"], ["force_n", "force"]] },
  { id: "plot-valve", title: "Valve", y: "volts (V)", channels: [["command_v", "command"], ["spool_v", "spool"]], band: true },
  { id: "plot-position", title: "Test article", y: "position (mm)", channels: [["test_position_mm", "position"]] },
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

export class LiveView {
  constructor({ onFrame, buckets = 5 }) {
    this.onFrame = onFrame;
    this.buckets = buckets;
    this.rings = Object.fromEntries(LIVE_CHANNELS.map((c) => [c, new Ring()]));
    this.runId = undefined;
    this.lastTick = -1;
    this.dirty = false;
    this.frames = 0;
    this.saturationV = 10;
    this.socket = null;
    this.stopped = false;
    this.drawn = false;
    this.lastRender = 0;
  }

  start() {
    this.stopped = false;
    this.connect();
    const loop = (now) => {
      if (this.stopped) return;
      if (this.dirty && now - this.lastRender >= 1000 / MAX_RENDER_HZ && this.visible()) {
        this.dirty = false;
        this.lastRender = now;
        this.render();
      }
      requestAnimationFrame(loop);
    };
    requestAnimationFrame(loop);
  }

  // Only draw what can be seen: the plots' section is shown and the page is visible.
  visible() {
    const el = document.getElementById(LIVE_PLOTS[0].id);
    return !document.hidden && !!el && el.offsetParent !== null;
  }

  stop() {
    this.stopped = true;
    if (this.socket) this.socket.close();
  }

  connect() {
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const socket = new WebSocket(`${scheme}://${location.host}/api/v1/stream`);
    this.socket = socket;
    socket.onopen = () => socket.send(JSON.stringify({ channels: LIVE_CHANNELS, buckets: this.buckets }));
    socket.onmessage = (event) => {
      const frame = JSON.parse(event.data);
      if (frame.type === "frame") this.ingest(frame);
    };
    socket.onclose = () => {
      if (this.socket === socket && !this.stopped) setTimeout(() => this.connect(), 1000);
    };
  }

  clear() {
    for (const ring of Object.values(this.rings)) ring.clear();
    this.lastTick = -1;
    this.dirty = true;
  }

  ingest(frame) {
    this.frames++;
    const runId = frame.bench && frame.bench.run ? frame.bench.run.run_id : null;
    if (runId && runId !== this.runId) this.clear();        // a new run: start a new window
    if (runId) this.runId = runId;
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
      }
      this.lastTick = frame.last_tick;
      const tMin = frame.last_tick * frame.period_s - WINDOW_S;
      for (const ring of Object.values(this.rings)) ring.dropBefore(tMin);
      this.dirty = true;
    }
    if (this.onFrame) this.onFrame(frame);
  }

  render() {
    const tEnd = Math.max(WINDOW_S, ...Object.values(this.rings).map((r) => (r.length ? r.t[(r.start + r.length - 1) % r.capacity] : 0)));
    for (const plot of LIVE_PLOTS) {
      const el = document.getElementById(plot.id);
      if (!el) continue;
      const data = plot.channels.map(([name, label]) => {
        const { x, y } = this.rings[name].arrays();
        return { type: TRACE_TYPE, mode: "lines", name: label, x, y, line: { width: 1 } };
      });
      const layout = baseLayout(plot.title, "run time (s)", plot.y);
      layout.xaxis.range = [tEnd - WINDOW_S, tEnd];
      if (plot.band) {
        const v = this.saturationV;
        layout.shapes = [v, -v].map((y) => ({ type: "line", xref: "paper", x0: 0, x1: 1, y0: y, y1: y, line: { color: "#c0392b", dash: "dash", width: 1 } }));
        layout.yaxis.range = [-1.2 * v, 1.2 * v];
      }
      Plotly.react(el, data, layout, { displaylogo: false, responsive: true });
    }
    this.drawn = true;
  }
}
