// The compensate view: drive iteration of a stored force profile as a background job (progress
// from the stream's live jobs), the error per repeat, the target against the force of the last
// kept repeat and the drive against the target, the final figures and the drive's report.
import { API, get, post } from "./api.js";
import { subscribe } from "./store.js";
import { $, PLOT_CONFIG, fieldErrors, fillTable, fmt, refusal, say } from "./ui.js";

const LIVE = new Set(["queued", "running"]);

let drive = null;  // the drive shown, as GET /drives/{id} gives it
let shownRepeats = -1;  // repeats drawn in the error plot

const layout = (x, y, extra = {}) => ({
  margin: { l: 70, r: 20, t: 20, b: 50 }, xaxis: { title: { text: x } }, yaxis: { title: { text: y } },
  legend: { orientation: "h", y: -0.3 }, ...extra,
});

async function fillProfiles() {
  const kept = $("compensate-profile").value;
  const force = (await get("/profiles")).filter((p) => (p.body.mode || "force") === "force" && !p.body.virtual_load);
  $("compensate-profile").replaceChildren(...force.map((p) => new Option(`${p.name} (v${p.version})`, p.id)));
  if (kept) $("compensate-profile").value = kept;
}

export async function loadCompensate() {
  try {
    await fillProfiles();
    if (!drive) {
      const [latest] = await get("/drives?limit=1");
      if (latest) show(latest);
    }
  } catch (error) {
    refusal("Compensate", error);
  }
}

function plotErrors(history) {
  const trace = {
    type: "bar", name: "rms error", x: history.map((h) => h.index), y: history.map((h) => h.rms_error_n),
    marker: { color: history.map((h) => (h.accepted ? "seagreen" : "firebrick")) },
    text: history.map((h) => (h.accepted ? "kept" : `refused: ${h.reason}`)),
  };
  Plotly.react($("compensate-error"), [trace], layout("repeat", "rms error (N)", { xaxis: { dtick: 1, title: { text: "repeat" } }, yaxis: { type: "log", title: { text: "rms error (N)" } } }), PLOT_CONFIG);
  shownRepeats = history.length;
}

async function plotSamples() {
  const s = await get(`/drives/${drive.id}/samples?max_points=3000`);
  const line = (name, y) => ({ type: "scattergl", mode: "lines", name, x: s.time_s, y });
  Plotly.react($("compensate-force"), [line("target", s.target_n), line("force (last kept repeat)", s.force_n)], layout("time (s)", "force (N)"), PLOT_CONFIG);
  Plotly.react($("compensate-drive"), [line("target", s.target_n), line("drive", s.drive_n)], layout("time (s)", "force (N)"), PLOT_CONFIG);
}

function showFinal(final) {
  const check = final.drive_saturation;
  fillTable($("compensate-final"), ["figure", "value"], [
    ["rms error (N)", fmt(final.rms_error_n)], ["first repeat's rms error (N)", fmt(final.initial_rms_error_n)],
    ["reduction", fmt(final.reduction, 3)], ["max abs error (N)", fmt(final.max_abs_error_n)], ["noise floor (N)", fmt(final.noise_floor_n)],
    ["repeats run / kept", `${final.iterations_run} / ${final.iterations_kept}`], ["stopped", final.stopped],
    ["drive's own saturation margin", `${fmt(check.min_margin, 3)}${check.feasible ? "" : ` (${check.violations.length} violation(s))`}`],
  ]);
}

function show(shown) {
  const before = drive;
  drive = shown;
  const live = LIVE.has(drive.state);
  const repeats = `${drive.history.length} of at most ${drive.max_iterations + 1} repeats`;
  $("compensate-status").textContent = `Drive ${drive.id} of ${drive.profile_name} (v${drive.profile_version}): ${drive.state}, ${repeats}${live && drive.message ? `: ${drive.message}` : ""}${drive.error ? `: ${drive.error}` : ""}`;
  $("compensate-progress").value = drive.progress;
  $("compensate-cancel").disabled = !live;
  $("compensate-report").hidden = live;
  $("compensate-report").href = `${API}/drives/${drive.id}/report`;
  if (!before || before.id !== drive.id || drive.history.length !== shownRepeats) plotErrors(drive.history);
  $("compensate-result").hidden = drive.final === null;
  if (drive.final !== null && (!before || before.id !== drive.id || before.final === null)) {
    showFinal(drive.final);
    plotSamples().catch((error) => refusal("Drive samples", error));
  }
}

// Read the drive shown again; only the answer to the latest read is shown (an earlier one that
// arrives after it would show an older state).
let reads = 0;
function refresh() {
  const read = ++reads;
  get(`/drives/${drive.id}`).then((body) => { if (read === reads) show(body); }, (error) => refusal("Drive", error));
}

// The stream's live jobs: follow the drive shown; read it again when its job reports (a repeat
// ended) and once more when the job leaves the live ones (it has ended).
let lastMessage = null;
subscribe((state, previous) => {
  if (!drive || !drive.job_id) return;
  const live = state.jobs.find((j) => j.id === drive.job_id);
  const was = (previous.jobs || []).some((j) => j.id === drive.job_id);
  if ((live && live.message !== lastMessage) || (!live && was)) {
    lastMessage = live ? live.message : null;
    refresh();
  }
});

async function start(event) {
  event.preventDefault();
  $("compensate-errors").replaceChildren();
  const body = {
    profile_id: Number($("compensate-profile").value),
    iterations: Number($("compensate-iterations").value),
    target_rms_n: Number($("compensate-target").value || 0),
    model_only: $("compensate-model-only").checked,
  };
  try {
    drive = null;
    reads += 1;  // a read of the drive shown before is not shown
    show(await post("/drives", body));
    say(`Drive iteration started for ${drive.profile_name}`);
  } catch (error) {
    if (error.status === 422) $("compensate-errors").replaceChildren(...fieldErrors(error, "request").map((text) => Object.assign(document.createElement("li"), { textContent: text })));
    refusal("Start iteration", error);
  }
}

export function wireCompensate() {
  $("compensate-form").addEventListener("submit", start);
  $("compensate-cancel").onclick = () => post(`/drives/${drive.id}/cancel`).then(refresh, (error) => refusal("Cancel iteration", error));
}
