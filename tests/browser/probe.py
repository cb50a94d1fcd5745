"""A probe the tests put into the page (``page.add_init_script(PROBE)``), so the console needs
no hooks of its own: it wraps the WebSocket (frames received, their seq gaps, the time the
page's message handler takes) and Plotly.react inside animation frames (redraws of the live
force plot, the time each animation frame that redraws takes). ``window.__probe`` holds the
counts; ``drain()`` hands over the timings (ms) gathered since the last drain."""

from __future__ import annotations

PROBE = """
(() => {
  const probe = { frames: 0, seq: null, skipped: 0, renders: 0, ingest: [], render: [] };
  probe.drain = () => {
    const out = { ingest: probe.ingest, render: probe.render };
    probe.ingest = []; probe.render = [];
    return out;
  };
  window.__probe = probe;
  const Native = window.WebSocket;
  window.WebSocket = class extends Native {
    set onmessage(handler) {
      super.onmessage = (event) => {
        const began = performance.now();
        handler.call(this, event);
        probe.ingest.push(performance.now() - began);
        const frame = JSON.parse(event.data);
        if (frame.type !== "frame") return;
        probe.frames++;
        if (probe.seq !== null && frame.seq > probe.seq + 1) probe.skipped += frame.seq - probe.seq - 1;
        probe.seq = frame.seq;
      };
    }
    get onmessage() { return super.onmessage; }
  };
  let reacts = 0;
  const nativeRaf = window.requestAnimationFrame.bind(window);
  window.requestAnimationFrame = (callback) => nativeRaf((now) => {
    const before = reacts, began = performance.now();
    callback(now);
    if (reacts > before) probe.render.push(performance.now() - began);
  });
  document.addEventListener("DOMContentLoaded", () => {
    const react = window.Plotly.react;
    window.Plotly.react = function (el, ...rest) {
      reacts++;
      if (el && el.id === "plot-force") probe.renders++;
      return react.call(this, el, ...rest);
    };
  });
})();
"""

#: Redraws of the live force plot so far.
RENDERS = "() => window.__probe.renders"
