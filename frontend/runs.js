// The runs view: the history with filters, and a run's page: stored data (full detail on zoom),
// metrics, timing, events, the frequency response of sweeps, downloads.
import { get, API } from "./api.js";
import { TRACE_TYPE, baseLayout } from "./live.js";
import { $, refusal, fmt, metricsTable, metricInfo, fillTable, el, PLOT_CONFIG } from "./ui.js";
import { href } from "./router.js";

const MAX_POINTS = 2000;
const CHANNELS = ["force_n", "force_ref_n", "command_v", "spool_v", "test_position_mm", "test_setpoint_mm"];
const LOAD_CHANNELS = ["test_position_mm", "force_n", "virtual_load_n"];
const LOAD_METRICS = ["rendered_stiffness_n_per_mm", "rendered_phase_deg", "virtual_load_error_rms_n", "virtual_load_error_on_truth", "rendered_dual_ten_gain_hz", "rendered_dual_ten_phase_hz"];
const SWEEPS = new Set(["chirp", "multisine"]);
const FILTER_DELAY_MS = 300;

let shown = null;      // the run on the page
let filterTimer = null;

export async function loadRuns() {
  const query = new URLSearchParams();
  if ($("runs-state").value) query.set("state", $("runs-state").value);
  if ($("runs-profile-name").value.trim()) query.set("profile_name", $("runs-profile-name").value.trim());
  try {
    const runs = await get(`/runs${query.size ? `?${query}` : ""}`);
    const body = $("runs-table").tBodies[0];
    body.replaceChildren();
    for (const run of runs) {
      const row = body.insertRow();
      row.dataset.state = run.state;
      row.insertCell().textContent = run.started_at ? new Date(run.started_at).toLocaleString() : "–";
      const open = el("a", { href: href("runs", run.id), "aria-label": `Open run ${run.profile_name} ${run.id.slice(0, 8)}` }, run.profile_name);
      row.insertCell().append(open);
      row.insertCell().textContent = run.state;
      row.insertCell().textContent = fmt(run.duration_s, 4);
      row.insertCell().textContent = run.samples;
    }
    $("runs-count").textContent = `${runs.length} run${runs.length === 1 ? "" : "s"}`;
  } catch (error) {
    refusal("Runs", error);
  }
}

export function wireRuns() {
  $("refresh-runs").onclick = loadRuns;
  $("runs-state").onchange = loadRuns;
  $("runs-profile-name").oninput = () => {
    clearTimeout(filterTimer);
    filterTimer = setTimeout(loadRuns, FILTER_DELAY_MS);
  };
}

const sweeps = (run) => (run.profile.reference || []).some((segment) => SWEEPS.has(segment.type));

/** A run's page (#/runs/<id>). */
export async function openRun(id) {
  try {
    const [run, events] = await Promise.all([get(`/runs/${id}`), get(`/runs/${id}/events`)]);
    shown = run;
    $("run-detail").hidden = false;
    $("run-title").textContent = `${run.profile_name}: ${run.state} (${id.slice(0, 8)})`;
    $("run-compensator").textContent = compensatorText(run.compensator);
    links(id);
    metricsTable($("run-metrics"), run.metrics, await metricInfo());
    metricsTable($("run-timing"), timingRows(run));
    fillTable($("run-events"), ["run time (s)", "kind", "details"], events.map(eventRow));
    await plotData(run);
    $("run-load").hidden = !run.profile.virtual_load;
    if (run.profile.virtual_load) {
      $("run-load-source").textContent = loadSource(run);
      await plotLoad(run, await metricInfo());
    }
    $("run-frf").hidden = !sweeps(run);
    $("run-frf-note").textContent = "";
    if (sweeps(run)) await plotFrf(run).catch((error) => { $("run-frf-note").textContent = `No frequency response: ${error.detail || error}`; });
  } catch (error) {
    refusal("Open run", error);
  }
}

function links(id) {
  const set = (link, href, file) => { link.href = href; link.setAttribute("download", file); };
  set($("run-csv"), `${API}/runs/${id}/data.csv`, `run-${id}.csv`);
  set($("run-mat"), `${API}/runs/${id}/export?format=mat`, `run-${id}.mat`);
  set($("run-h5"), `${API}/runs/${id}/export?format=h5`, `run-${id}.h5`);
  set($("run-report"), `${API}/runs/${id}/report`, `run-${id}-report`);
}

// One line on the compensator that ran (the run's compensator record).
function compensatorText(record) {
  if (!record) return "Compensator: not recorded";
  const final = record.final || {};
  if (record.method === "drive") return `Compensator: drive ${record.drive_id} (repeat ${record.drive_iteration} of its iteration)`;
  if (record.method === "apc") return `Compensator: amplitude-phase control, gain ${fmt(final.gain)}, phase ${fmt(final.phase_deg)}°, ${final.status || "running"}`;
  if (record.method === "pvc") {
    return `Compensator: peak-valley control, amplitude ${fmt(final.amplitude_correction)}, mean ${fmt(final.mean_correction_n)} N, ${final.status || "running"}`;
  }
  return "Compensator: none";
}

function timingRows(run) {
  const timing = run.timing || {};
  const rows = { "samples": run.samples, "period (s)": run.period_s, "recorded duration (s)": run.duration_s, "late ticks": timing.late_ticks };
  for (const [key, value] of Object.entries(timing)) {
    if (value && typeof value === "object") for (const [stat, v] of Object.entries(value)) rows[`${key} ${stat}`] = v;
    else if (key !== "late_ticks") rows[key] = value;
  }
  return rows;
}

function eventRow(event) {
  const { kind, time_s: timeS, tick, ...rest } = event;
  delete rest.run_tick;
  return [timeS, kind, Object.entries(rest).map(([k, v]) => `${k}: ${fmt(v)}`).join(", ")];
}

// --- a virtual-load run: force against the test article's position, and its metrics ----

// What computed a run's load: an FMU's model, file, FMI version and SHA-256 (pinned at the
// run's start), a stream's port and statistics, or the compiled model.
function loadSource(run) {
  const load = run.profile.virtual_load, info = (run.timing || {}).virtual_load || {};
  if (load.model === "fmu") return `Model: FMU ${info.fmu ?? "?"} (${info.file ?? load.path}, FMI ${info.fmi_version ?? "?"}), SHA-256 ${load.sha256 ?? info.sha256}`;
  if (load.model === "stream") return `Model: stream on UDP port ${load.port}: ${info.frames ?? 0} frames kept, ${info.dropped ?? 0} dropped, ${info.lost ?? 0} lost`;
  return `Model: ${load.model} (compiled)`;
}

async function plotLoad(run, info) {
  const query = new URLSearchParams({ channels: LOAD_CHANNELS.join(","), max_points: String(MAX_POINTS) });
  const stored = await get(`/runs/${run.id}/data?${query}`);
  if (shown !== run) return;
  const c = stored.channels;
  const trace = (name, y) => ({ type: TRACE_TYPE, mode: "lines", name, x: c.test_position_mm, y, line: { width: 1 } });
  const data = [trace("measured force (N)", c.force_n), trace("model's force virtual_load_n (N)", c.virtual_load_n)];
  const layout = baseLayout(`Force against the test article's position (${stored.samples} samples${stored.decimated ? ", min/max decimated" : ""})`, "test-article position (mm)", "force (N)");
  layout.uirevision = run.id;
  await Plotly.react($("plot-load"), data, layout, PLOT_CONFIG);
  const metrics = Object.fromEntries(LOAD_METRICS.filter((key) => key in (run.metrics || {})).map((key) => [key, run.metrics[key]]));
  metricsTable($("run-load-metrics"), metrics, info);
}

// --- stored data: four stacked plots on one time axis; zooming refetches the range -------

async function plotData(run, range = null) {
  const query = new URLSearchParams({ channels: CHANNELS.join(","), max_points: String(MAX_POINTS) });
  if (range) {
    query.set("start_s", String(Math.max(0, range[0])));
    query.set("end_s", String(Math.max(0, range[1])));
  }
  const stored = await get(`/runs/${run.id}/data?${query}`);
  if (shown !== run) return;
  const t = stored.time_s, c = stored.channels;
  const error = c.force_ref_n.map((ref, i) => ref - c.force_n[i]);
  const unit = run.profile.mode === "open_loop" ? "V" : "N";
  const trace = (name, y, axis) => ({ type: TRACE_TYPE, mode: "lines", name, x: t, y, yaxis: axis, line: { width: 1 } });
  const data = [
    trace(`reference (${unit})`, c.force_ref_n, "y"), trace("force (N)", c.force_n, "y"),
    trace("force error (N)", error, "y2"),
    trace("command (V)", c.command_v, "y3"), trace("spool (V)", c.spool_v, "y3"),
    trace("test-article position (mm)", c.test_position_mm, "y4"), trace("set-point (mm)", c.test_setpoint_mm, "y4"),
  ];
  const detail = range ? `${stored.samples} samples in ${fmt(range[0], 3)}..${fmt(range[1], 3)} s` : `${stored.samples} samples`;
  const layout = baseLayout(`Stored data (${detail}${stored.decimated ? ", min/max decimated" : ", every sample"})`, "run time (s)", "force (N)");
  layout.uirevision = run.id;
  layout.xaxis.anchor = "y4";
  layout.yaxis.domain = [0.76, 1];
  layout.yaxis2 = { title: { text: "error (N)" }, domain: [0.51, 0.73], anchor: "x" };
  layout.yaxis3 = { title: { text: "valve (V)" }, domain: [0.26, 0.48], anchor: "x" };
  layout.yaxis4 = { title: { text: "position (mm)" }, domain: [0, 0.23], anchor: "x" };
  layout.legend = { orientation: "v", x: 1.01, y: 1 };
  layout.margin.r = 200;
  if (range) layout.xaxis.range = range;
  const plot = $("plot-run");
  await Plotly.react(plot, data, layout, PLOT_CONFIG);
  if (!plot.dataset.zoomable) {
    plot.dataset.zoomable = "yes";
    plot.on("plotly_relayout", (change) => {
      if (change["xaxis.autorange"]) plotData(shown).catch((e) => refusal("Stored data", e));
      else if ("xaxis.range[0]" in change || "xaxis.range" in change) {
        const range = change["xaxis.range"] || [change["xaxis.range[0]"], change["xaxis.range[1]"]];
        plotData(shown, range.map(Number)).catch((e) => refusal("Stored data", e));
      }
    });
  }
}

// --- frequency response: gain and phase with the dual-ten band --------------------------

async function plotFrf(run) {
  const frf = await get(`/runs/${run.id}/frf`);
  if (shown !== run) return;
  const gainTol = frf.gain_tolerance_db, phaseTol = frf.phase_tolerance_deg;
  const data = [
    { type: "scatter", mode: "lines", name: "gain (dB)", x: frf.freq_hz, y: frf.gain_db, line: { color: "#2563eb" } },
    { type: "scatter", mode: "lines", name: "phase (deg)", x: frf.freq_hz, y: frf.phase_deg, yaxis: "y2", line: { color: "#b45309" } },
  ];
  const band = (yref, y) => ({ type: "rect", xref: "paper", x0: 0, x1: 1, yref, y0: -y, y1: y, fillcolor: "#16a34a", opacity: 0.15, line: { width: 0 } });
  const mark = (x, text) => ({ type: "line", xref: "x", x0: x, x1: x, yref: "paper", y0: 0, y1: 1, line: { color: "#c0392b", dash: "dot", width: 1.5 }, label: { text, textposition: "middle", font: { size: 11, color: "#c0392b" } } });
  const layout = baseLayout(`Frequency response ${frf.output} / ${frf.input}; dual-ten ${fmt(frf.dual_ten_magnitude_hz, 3)} Hz (±${gainTol} dB), ${fmt(frf.dual_ten_phase_hz, 3)} Hz (±${phaseTol}°)`, "frequency (Hz)", "gain (dB)");
  layout.xaxis = { ...layout.xaxis, type: "log", anchor: "y2" };
  layout.yaxis.domain = [0.53, 1];
  layout.yaxis2 = { title: { text: "phase (deg)" }, domain: [0, 0.47], anchor: "x" };
  layout.shapes = [band("y", gainTol), band("y2", phaseTol), mark(frf.dual_ten_magnitude_hz, "dual-ten gain"), mark(frf.dual_ten_phase_hz, "dual-ten phase")];
  layout.uirevision = run.id;
  const plot = $("plot-frf");
  await Plotly.react(plot, data, layout, PLOT_CONFIG);
}
