// The identify view: fit bench parameters to ended runs as a background job (progress from the
// stream's live jobs), read the estimates, open a validation report on runs the fit did not use,
// and (admin) accept the result as the bench's next configuration version.
import { API, get, post } from "./api.js";
import { subscribe } from "./store.js";
import { $, el, fillTable, fmt, refusal, say } from "./ui.js";

const LIVE_RUN_STATES = new Set(["pending", "running"]);

let me = null;
let job = null;      // the fit shown: {id, state, ...} as GET /jobs/{id} gives it
let fitKeys = null;  // GET /fit-keys, once

const runLabel = (run) => `${run.id.slice(0, 8)} ${run.profile_name} (${run.state}${run.started_at ? `, ${new Date(run.started_at).toLocaleString()}` : ""})`;
const picked = (select) => Array.from(select.selectedOptions, (option) => option.value);

async function fillKeys() {
  fitKeys ??= await get("/fit-keys");
  if ($("identify-keys").querySelector("input")) return;
  for (const { key, channels } of fitKeys) {
    const box = el("input", { type: "checkbox", value: key, id: `fit-${key}` });
    $("identify-keys").append(el("label", { for: `fit-${key}`, title: `informed by ${channels.join(", ")}` }, box, ` ${key}`));
  }
}

async function fillRuns() {
  const runs = (await get("/runs?limit=200")).filter((run) => !LIVE_RUN_STATES.has(run.state));
  const options = () => runs.map((run) => new Option(runLabel(run), run.id));
  for (const id of ["identify-runs", "identify-validation-runs"]) {
    const kept = new Set(picked($(id)));
    $(id).replaceChildren(...options());
    for (const option of $(id).options) option.selected = kept.has(option.value);
  }
  const rest = $("identify-rest").value;
  $("identify-rest").replaceChildren(new Option("none: a simulated rest", ""), ...options());
  $("identify-rest").value = rest;
}

export async function loadIdentify(user) {
  me = user;
  $("identify-accept").hidden = me.role !== "admin";
  try {
    await Promise.all([fillKeys(), fillRuns()]);
    if (!job) {
      const latest = (await get("/jobs")).find((j) => j.kind === "identify");
      if (latest) show(latest);
    }
  } catch (error) {
    refusal("Identify", error);
  }
}

function show(shown) {
  job = shown;
  const live = ["queued", "running", "cancelling"].includes(job.state);
  $("identify-status").textContent = `Fit ${job.id.slice(0, 8)} (${job.title}): ${job.state}${live && job.message ? `: ${job.message}` : ""}${job.error ? `: ${job.error}` : ""}`;
  $("identify-progress").value = job.state === "done" ? 1 : job.progress;
  $("identify-cancel").disabled = !live;
  $("identify-result").hidden = job.state !== "done";
  if (job.state === "done") showResult(job.result);
}

function showResult(result) {
  const from = result.start.method === "frequency" ? "the frequency-domain fit of the linear model" : "the bench";
  $("identify-title").textContent = `Estimates of fit ${job.id.slice(0, 8)}, started from ${from}`;
  fillTable($("identify-estimates"), ["parameter", "value", "95 % low", "95 % high", "initial", "start"],
    // six digits: the intervals are often a few hundredths of a per cent wide
    Object.entries(result.parameters).map(([key, p]) => [key, ...[p.value, p.ci95[0], p.ci95[1], p.initial, result.start[key]].map((v) => fmt(v, 6))]));
  fillTable($("identify-residuals"), ["channel", "residual rms"], Object.entries(result.residual_rms));
  $("identify-warnings").replaceChildren(...(result.warnings.length ? result.warnings : ["no warnings"]).map((w) => el("li", {}, w)));
  $("identify-accepted").replaceChildren();
}

// The stream's live jobs: follow the fit shown; once it leaves them it has ended, read it once.
subscribe((state, previous) => {
  if (!job) return;
  const live = state.jobs.find((j) => j.id === job.id);
  if (live) {
    show({ ...job, ...live });
  } else if ((previous.jobs || []).some((j) => j.id === job.id)) {
    get(`/jobs/${job.id}`).then(show, (error) => refusal("Fit", error));
  }
});

async function start(event) {
  event.preventDefault();
  const body = {
    run_ids: picked($("identify-runs")),
    fit: Array.from($("identify-keys").querySelectorAll("input:checked"), (box) => box.value),
    rest_run_id: $("identify-rest").value || null,
    max_iterations: Number($("identify-iterations").value),
  };
  try {
    show(await post("/identify", body));
    say(`Fit started: ${job.title}`);
  } catch (error) {
    refusal("Start fit", error);
  }
}

// The design figures shown before and after an acceptance, per direction.
const FIGURES = [
  ["closed-loop bandwidth (Hz)", (d) => d.closed_loop.bandwidth_hz],
  ["phase margin (deg)", (d) => d.closed_loop.phase_margin_deg],
  ["gain margin (dB)", (d) => d.closed_loop.gain_margin_db],
  ["reference feedforward gain (V s/N)", (d) => d.reference_ff_gain_v_s_per_n],
  ["disturbance feedforward gain (V/(mm/s))", (d) => d.disturbance_ff_gain_v_per_mm_s],
];

async function accept(event) {
  event.preventDefault();
  try {
    const made = await post(`/jobs/${job.id}/accept`, { comment: $("identify-comment").value });
    const rows = Object.entries(made.provenance.diff).map(([key, d]) => [key, d.before, d.after]);
    for (const direction of ["extension", "retraction"]) {
      for (const [name, value] of FIGURES) rows.push([`${direction} ${name}`, value(made.figures_before[direction]), value(made.figures_after[direction])]);
    }
    fillTable($("identify-accepted"), ["", `version ${made.provenance.from_version}`, `version ${made.version}`], rows);
    $("identify-accepted").createCaption().textContent = `Bench version ${made.version}, in force from the next start`;
    say(`Accepted as bench version ${made.version}`);
  } catch (error) {
    refusal("Accept", error);
  }
}

function validate(event) {
  event.preventDefault();
  const runs = picked($("identify-validation-runs"));
  if (!runs.length) return say("Validation: pick one or more runs the fit did not use", "error");
  const query = new URLSearchParams(runs.map((id) => ["run_id", id]));
  window.open(`${API}/jobs/${job.id}/validation?${query}`, "_blank", "noopener");
  return undefined;
}

export function wireIdentify() {
  $("identify-form").addEventListener("submit", start);
  $("identify-cancel").onclick = () => post(`/jobs/${job.id}/cancel`).then(show, (error) => refusal("Cancel fit", error));
  $("identify-accept").addEventListener("submit", accept);
  $("identify-validate").addEventListener("submit", validate);
}
