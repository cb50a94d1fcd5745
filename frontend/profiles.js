// The Profiles view: the library and the users' profiles with their versions, the editor,
// the feasibility check (load locus against the saturation curves) and the prediction; and
// the bench view's profile choice, which starts on a profile the feasibility check accepts,
// and its drive choice (a stored drive of that profile to play).
import { ApiError, get, post } from "./api.js";
import { TRACE_TYPE, baseLayout } from "./live.js";
import { $, say, refusal, fieldErrors, fmt, metricsTable, metricInfo, PLOT_CONFIG } from "./ui.js";
import { ProfileEditor } from "./editor.js";
import { go, record } from "./router.js";

const profiles = {
  list: [],
  shownVersion: null,  // an older version of the selected profile, when one is picked
  verdicts: new Map(),  // "id:version" -> promise of the check's `feasible` (null: no force locus to check)
  chosen: false,        // the operator picked the bench's profile: no preselection any more
  benchName: null,      // the console's bench configuration, once read
};

/** The console's bench: a profile meant for another says so in its detail. */
export function setBench(name) {
  profiles.benchName = name;
  if ($("profile-list").value) showProfileDetail();
}

// "Meant for the bench X" and whether that is another bench than the console's.
function benchNote(body) {
  if (!body.bench) return "";
  const other = profiles.benchName && body.bench !== profiles.benchName ? ` — not this console's bench (${profiles.benchName})` : "";
  return `. Meant for the bench “${body.bench}”${other}`;
}

const GROUPS = [["library", "Library (read-only)"], ["user", "User profiles"]];

/** Fetch the profiles into both lists (the Profiles view's and the bench view's), keeping the selections. */
export async function loadProfiles() {
  profiles.list = await get("/profiles");
  for (const select of [$("run-profile"), $("profile-list")]) {
    const keep = select.value;
    select.replaceChildren(...GROUPS.map(([source, label]) => {
      const group = document.createElement("optgroup");
      group.label = label;
      group.append(...profiles.list.filter((p) => p.source === source).map((p) => new Option(p.name, p.id)));
      return group;
    }).filter((group) => group.children.length));
    select.value = keep;  // none ("") until chosen
  }
  if (!profiles.chosen && !$("run-profile").value) preselectFeasible();
  showRunDrives();
}

// The drives a run of the bench view's profile may play: those done for its latest version (the
// server refuses one of another bench configuration or controller settings, naming drive_id).
async function showRunDrives() {
  const select = $("run-drive");
  const p = profiles.list.find((q) => String(q.id) === $("run-profile").value);
  const drives = p ? await get(`/drives?profile_id=${p.id}`).catch(() => []) : [];
  if (!p || String(p.id) !== $("run-profile").value) return;  // another profile was chosen meanwhile
  const keep = select.value;
  const playable = drives.filter((d) => d.state === "done" && d.profile_version === p.version);
  select.replaceChildren(
    new Option("none (the profile's reference)", ""),
    ...playable.map((d) => new Option(`drive ${d.id}: rms error ${fmt(d.final.initial_rms_error_n)} → ${fmt(d.final.rms_error_n)} N`, d.id)),
  );
  select.value = playable.some((d) => String(d.id) === keep) ? keep : "";
}

/** The drive chosen for the bench view's run, or null. */
export function chosenDrive() {
  return Number($("run-drive").value) || null;
}

// The check's verdict on a profile's latest version, asked once (POST /profiles/{id}/check).
function verdict(p) {
  const key = `${p.id}:${p.version}`;
  if (!profiles.verdicts.has(key)) {
    profiles.verdicts.set(key, post(`/profiles/${p.id}/check`).then((r) => r.feasible, () => null));
  }
  return profiles.verdicts.get(key);
}

// The bench view offers the first profile in the list that the feasibility check accepts.
async function preselectFeasible() {
  for (const p of profiles.list) {
    if (p.body.mode === "open_loop") continue;  // no force locus: nothing to check
    if ((await verdict(p)) !== true) continue;
    if (!profiles.chosen && !$("run-profile").value) {
      $("run-profile").value = String(p.id);
      showRunDrives();
    }
    return;
  }
}

// The selected profile at the version chosen in "Version" (the latest unless another is picked).
function selectedProfile() {
  const id = Number($("profile-list").value);
  const p = profiles.list.find((q) => q.id === id) || null;
  return p && profiles.shownVersion && profiles.shownVersion.id === p.id ? profiles.shownVersion : p;
}

function showProfileDetail() {
  const listed = profiles.list.find((q) => q.id === Number($("profile-list").value));
  if (!listed) return;
  if (!profiles.shownVersion || profiles.shownVersion.id !== listed.id) {
    profiles.shownVersion = null;
    $("profile-version").replaceChildren(...listed.versions.map((v) => new Option(`${v}${v === listed.version ? " (latest)" : ""}`, v)));
    $("profile-version").value = String(listed.version);
  }
  const p = selectedProfile();
  const latest = p.version === listed.version;
  $("profile-detail").textContent = `${p.name} — ${p.source}, version ${p.version} of ${listed.versions.length}${latest ? "" : ` (latest: ${listed.version})`}, mode ${p.body.mode || "force"}` + (p.body.description ? `: ${p.body.description}` : "") + benchNote(p.body);
  $("edit-profile").hidden = p.source === "library";
  $("predict-profile").disabled = !latest; // prediction runs on the stored latest version
  $("run-profile").value = String(p.id);
  profiles.chosen = true;
}

async function showVersion() {
  const listed = profiles.list.find((q) => q.id === Number($("profile-list").value));
  if (!listed) return;
  const version = Number($("profile-version").value);
  try {
    profiles.shownVersion = version === listed.version ? null : await get(`/profiles/${listed.id}?version=${version}`);
    showProfileDetail();
  } catch (error) {
    refusal("Version", error);
  }
}

/** The Profiles view, at the profile `id` (#/profiles/<id>) or at the one selected before. */
export async function showProfiles(id = null) {
  try {
    await loadProfiles();
  } catch (error) {
    return refusal("Profiles", error);
  }
  if (id !== null) {
    if (!profiles.list.some((p) => p.id === Number(id))) return say(`Profile ${id}: not found`, "error");
    $("profile-list").value = String(id);
  }
  showProfileDetail();
}

async function profileSaved(stored) {
  profiles.shownVersion = null;
  record("profiles", stored.id);
  await showProfiles(stored.id);
}

export function wireProfiles() {
  const editor = new ProfileEditor({ saved: profileSaved });
  const withProfile = (action, fn) => () => {
    const p = selectedProfile();
    if (!p) return say(`${action}: select a profile first`, "error");
    fn(p);
  };
  $("new-profile").onclick = () => editor.create();
  $("edit-profile").onclick = withProfile("Edit profile", (p) => editor.edit(p));
  $("copy-profile").onclick = withProfile("Copy to my profiles", (p) => editor.copy(p));
  $("profile-list").onchange = () => go("profiles", $("profile-list").value);
  $("profile-version").onchange = showVersion;
  $("check-profile").onclick = checkProfile;
  $("predict-profile").onclick = predictProfile;
  $("run-profile").addEventListener("change", () => { profiles.chosen = true; showRunDrives(); });
  $("run-drive").addEventListener("focus", showRunDrives);  // a drive learnt since the list was filled
}

// Plausible benches POST /profiles/check answers within the request at most; more are a
// background job (POST /profiles/check/tolerances), followed until it ends.
const SYNC_TOLERANCE_SAMPLES = 300;
const JOB_POLL_MS = 500;
let toleranceJob = null;  // the id of the tolerance check job followed

async function checkProfile() {
  const p = selectedProfile();
  if (!p) return say("Check feasibility: select a profile first", "error");
  let tolerances;
  try {
    tolerances = checkTolerances();
  } catch (error) {
    return say(`Check feasibility: tolerances: ${error.message}`, "error");
  }
  const asJob = tolerances !== null && (tolerances.samples ?? SYNC_TOLERANCE_SAMPLES) > SYNC_TOLERANCE_SAMPLES;
  toleranceJob = null;
  try {
    const result = await post("/profiles/check", tolerances && !asJob ? { profile: p.body, tolerances } : { profile: p.body });
    plotLocus(result);
    showTolerance(result.tolerance);
    const worst = result.violations.length ? `; ${result.violations.length} violating interval(s)` : "";
    $("check-summary").textContent = `${result.feasible ? "Feasible" : "NOT feasible: the valve saturates"}; minimum margin ${fmt(result.min_margin, 3)}${worst}`;
    $("check-summary").dataset.feasible = String(result.feasible);
    showLoadVerdict(result.virtual_load);
    if (!asJob) return say("Check feasibility: done");
    const job = await post("/profiles/check/tolerances", { profile: p.body, tolerances });
    say(`Check feasibility: ${job.title}: started`);
    followTolerance(job);
  } catch (error) {
    const problems = error instanceof ApiError && error.status === 422 ? fieldErrors(error, "profile") : null;
    if (!problems) return refusal("Check feasibility", error);
    // An FMU (or a stream's port) is checked by opening it: its refusal names the field.
    say(`Check feasibility: refused: ${problems.join("; ")}`, "error");
    if (problems.some((text) => text.startsWith("profile → virtual_load"))) {
      $("check-load").hidden = false;
      $("plot-impedance").hidden = true;
      $("check-load").textContent = `Virtual load REFUSED: ${problems.join("; ")}`;
      $("check-load").dataset.accepted = "false";
    }
  }
}

// A tolerance check job: its progress in the panel until it ends, then its answer (or why not).
async function followTolerance(job) {
  toleranceJob = job.id;
  while (["queued", "running", "cancelling"].includes(job.state)) {
    $("check-tolerance").hidden = false;
    $("check-tolerance").textContent = `Checking on plausible benches: ${job.state}${job.message ? `: ${job.message}` : ""}`;
    await new Promise((resolve) => setTimeout(resolve, JOB_POLL_MS));
    if (toleranceJob !== job.id) return;  // another check replaced it
    job = await get(`/jobs/${job.id}`);
  }
  if (toleranceJob !== job.id) return;
  toleranceJob = null;
  if (job.state !== "done") {
    showTolerance(null);
    return say(`Check feasibility on plausible benches: ${job.state}${job.error ? `: ${job.error}` : ""}`, "error");
  }
  showTolerance(job.result);
  say("Check feasibility: done");
}

// The Tolerances field: empty (none), JSON (the tolerances object as POST /profiles/check takes
// it), or a shipped campaign's name.
function checkTolerances() {
  const text = $("check-tolerances").value.trim();
  if (!text) return null;
  if (!text.startsWith("{")) return { campaign: text };
  const parsed = JSON.parse(text);
  if (typeof parsed !== "object" || parsed === null || Array.isArray(parsed)) throw new Error("expected a JSON object");
  return parsed;
}

// Feasibility on plausible benches: the fraction with its interval, and the margin's first-order
// index (bars) and rank correlation per parameter.
function showTolerance(t) {
  $("check-tolerance").hidden = $("plot-tolerance").hidden = !t;
  if (!t) return Plotly.purge($("plot-tolerance"));
  const pct = (v) => (v === null ? "–" : fmt(100 * v, 3));
  const [lo, hi] = t.feasible_fraction_ci95;
  $("check-tolerance").textContent = `Feasible on ${pct(t.feasible_fraction)} % of ${t.valid} plausible benches `
    + `(95 % CI ${pct(lo)} .. ${pct(hi)} %; ${t.source}, seed ${t.seed}); the parameter that matters most: ${t.most_important ?? "none"}`;
  $("check-tolerance").dataset.fraction = String(t.feasible_fraction);
  const data = [
    { type: "bar", name: "first-order index", x: t.parameters, y: t.parameters.map((k) => t.sensitivity_index[k]) },
    { type: "bar", name: "rank correlation", x: t.parameters, y: t.parameters.map((k) => t.sensitivity[k]) },
  ];
  const layout = baseLayout(`Minimum margin on plausible benches: p5 ${fmt(t.min_margin.p5, 3)}, p50 ${fmt(t.min_margin.p50, 3)}, p95 ${fmt(t.min_margin.p95, 3)}`,
    "parameter", "first-order index / rank correlation");
  layout.barmode = "group";
  layout.yaxis.range = [-1, 1];
  Plotly.react($("plot-tolerance"), data, layout, PLOT_CONFIG);
}

// A virtual load's verdict (accepted, or refused with the reason), its margins and rendered
// dual-ten band, and the Bode plot of the rendered impedance beside the commanded one.
function showLoadVerdict(load) {
  $("check-load").hidden = $("plot-impedance").hidden = !load;
  if (!load) return;
  if (load.external) {  // an FMU or a stream: checked by opening it (a refusal is a 422 naming the field), not linearised
    const e = load.external;
    const what = e.model === "fmu"
      ? `FMU ${e.fmu} (${e.file}, FMI ${e.fmi_version}), SHA-256 ${e.sha256}; step cost p99 ${fmt(e.step_cost_p99_s * 1e6, 3)} µs (at most 30 % of the period)`
      : `stream on UDP port ${e.port} (its force is not known before it runs)`;
    const fault = e.planned_fault ? `; WARNING ${e.planned_fault} (a run trips to an unload when it fails)` : "";
    const locus = e.planned_force_known ? "the locus includes its force on the planned motion" : "the locus does not include its force (not known beforehand)";
    $("check-load").textContent = `Virtual load accepted: ${what}${fault}; ${locus}; not linearised: no margins or rendered band`;
    $("check-load").dataset.accepted = "true";
    $("plot-impedance").hidden = true;
    return Plotly.purge($("plot-impedance"));
  }
  const { margins: m, rendered_dual_ten_hz: band, bode } = load;
  const verdict = m.accepted ? "Virtual load accepted" : `Virtual load REFUSED: ${m.reason}`;
  const bandText = band ? `; rendered dual-ten band: gain ${fmt(band.gain_hz, 3)} Hz, phase ${fmt(band.phase_hz, 3)} Hz, both ${fmt(band.combined_hz, 3)} Hz` : "";
  $("check-load").textContent = `${verdict}; gain margin ${fmt(m.gain_margin_db, 3)} dB, phase margin ${fmt(m.phase_margin_deg, 3)}° (at least 6 dB and 45° required)${bandText}`;
  $("check-load").dataset.accepted = String(m.accepted);
  if (!bode) return Plotly.purge($("plot-impedance"));
  const trace = (name, y, axis, dash) => ({ type: "scatter", mode: "lines", name, x: bode.freq_hz, y, yaxis: axis, line: { width: 1.5, dash } });
  const data = [
    trace("rendered gain", bode.rendered_gain_db, "y"), trace("commanded gain", bode.commanded_gain_db, "y", "dash"),
    trace("rendered phase", bode.rendered_phase_deg, "y2"), trace("commanded phase", bode.commanded_phase_deg, "y2", "dash"),
  ];
  const law = `k ${fmt(bode.stiffness_n_per_mm)} N/mm, c ${fmt(bode.damping_n_s_per_mm)} N·s/mm, m ${fmt(bode.mass_kg)} kg`;
  const layout = baseLayout(`Rendered impedance against the commanded one (${law})`, "frequency (Hz)", "gain (dB of N/mm)");
  layout.xaxis = { ...layout.xaxis, type: "log", anchor: "y2" };
  layout.yaxis.domain = [0.53, 1];
  layout.yaxis2 = { title: { text: "phase (deg)" }, domain: [0, 0.47], anchor: "x" };
  if (band) layout.shapes = [{ type: "line", xref: "x", x0: band.combined_hz, x1: band.combined_hz, yref: "paper", y0: 0, y1: 1, line: { color: "#c0392b", dash: "dot", width: 1.5 } }];
  Plotly.react($("plot-impedance"), data, layout, PLOT_CONFIG);
}

function plotLocus(result) {
  const { locus, saturation_curves: curves } = result;
  const bad = locus.margin.map((m) => m < result.margin_fraction);
  const pick = (arr) => arr.filter((_, i) => bad[i]);
  const data = [
    { type: "scatter", mode: "lines", name: "extension limit", x: curves.force_n, y: curves.extension_speed_mm_s, line: { color: "#2c3e50" } },
    { type: "scatter", mode: "lines", name: "retraction limit", x: curves.force_n, y: curves.retraction_speed_mm_s, line: { color: "#7f8c8d" } },
    { type: TRACE_TYPE, mode: "lines", name: "load locus", x: locus.force_n, y: locus.speed_mm_s, line: { color: "#2980b9", width: 1 } },
    { type: TRACE_TYPE, mode: "markers", name: "violations", x: pick(locus.force_n), y: pick(locus.speed_mm_s), marker: { color: "#c0392b", size: 5 } },
  ];
  Plotly.react($("plot-locus"), data, baseLayout("Load locus against saturation", "force (N)", "speed (mm/s)"), PLOT_CONFIG);
}

async function predictProfile() {
  const p = selectedProfile();
  if (!p) return say("Predict: select a profile first", "error");
  say("Predict: running…");
  try {
    const { metrics, trace } = await post(`/profiles/${p.id}/predict`);
    metricsTable($("predict-metrics"), metrics, await metricInfo());
    const data = [
      { type: TRACE_TYPE, mode: "lines", name: "force reference", x: trace.time_s, y: trace.force_ref_n, line: { width: 1 } },
      { type: TRACE_TYPE, mode: "lines", name: "predicted force", x: trace.time_s, y: trace.force_n, line: { width: 1 } },
      { type: TRACE_TYPE, mode: "lines", name: "predicted command", x: trace.time_s, y: trace.command_v, yaxis: "y2", line: { width: 1 } },
    ];
    const layout = baseLayout("Prediction", "time (s)", "force (N)");
    layout.yaxis2 = { title: { text: "command (V)" }, overlaying: "y", side: "right" };
    layout.margin.r = 60;
    Plotly.react($("plot-predict"), data, layout, PLOT_CONFIG);
    say("Predict: done");
  } catch (error) {
    refusal("Predict", error);
  }
}
