// The operator console: login, status header, bench, profiles, runs and design views.
import { ApiError, get, post, put, del, request, API } from "./api.js";
import { LiveView, TRACE_TYPE, baseLayout } from "./live.js";
import { $, say, refusal, fmt, metricsTable, metricInfo } from "./ui.js";
import { ProfileEditor } from "./editor.js";
import { loadRuns, openRun, wireRuns } from "./runs.js";
import { loadDesign, wireDesign } from "./design.js";
import { executionFrame, showPlans, wirePlans } from "./plans.js";
import { loadUsers, wireUsers } from "./users.js";

const LEASE_RENEW_MS = 10000;
const POLL_MS = 2000;

const app = {
  me: null,
  bench: null,        // last GET /bench or frame.bench
  profiles: [],
  live: null,
  timers: [],
  shownVersion: null,  // an older version of the selected profile, when one is picked
  editor: null,
  passwordForced: false,  // the password form is shown because the password must be changed
};
window.loadsimConsole = app; // for tests and debugging

// --- actions -------------------------------------------------------------------------

async function act(action, fn) {
  say(`${action}…`);
  try {
    const result = await fn();
    say(`${action}: done`);
    refreshBench();
    return result;
  } catch (error) {
    refusal(action, error);
    return undefined;
  }
}

// --- login ---------------------------------------------------------------------------

async function login(event) {
  event.preventDefault();
  $("login-error").textContent = "";
  try {
    await request("POST", "/auth/token", { username: $("login-username").value, password: $("login-password").value }, { form: true });
    await enter();
  } catch (error) {
    $("login-error").textContent = error instanceof ApiError ? `Login failed: ${error.detail}` : String(error);
  }
}

async function enter() {
  app.me = await get("/auth/me");
  $("login-view").hidden = true;
  if (app.me.must_change_password) return askPassword(true);
  $("console").hidden = false;
  $("hdr-user").textContent = `${app.me.username} (${app.me.role})`;
  $("nav-users").hidden = app.me.role !== "admin";
  app.live = new LiveView({ onFrame: (frame) => { showBench(frame.bench); showTiming(frame.timing); executionFrame(frame.execution); $("frame-count").textContent = app.live.frames; } });
  app.live.render();
  app.live.start();
  await refreshBench();
  await loadProfiles();
  app.timers.push(setInterval(refreshBench, POLL_MS));
  app.timers.push(setInterval(renewLease, LEASE_RENEW_MS));
}

// --- one's own password ---------------------------------------------------------------

function askPassword(forced) {
  app.passwordForced = forced;
  $("password-why").textContent = forced ? "Your password was generated for you: choose your own before you go on." : "";
  $("password-cancel").hidden = forced;
  $("password-form").reset();
  $("password-error").textContent = "";
  $("console").hidden = true;
  $("password-view").hidden = false;
  $("password-current").focus();
}

function leavePassword() {
  $("password-view").hidden = true;
  $("console").hidden = false;
}

async function changePassword(event) {
  event.preventDefault();
  $("password-error").textContent = "";
  if ($("password-new").value !== $("password-repeat").value) {
    $("password-error").textContent = "Not changed: the two new passwords differ";
    return;
  }
  try {
    await post("/auth/password", { current_password: $("password-current").value, new_password: $("password-new").value });
  } catch (error) {
    $("password-error").textContent = error instanceof ApiError ? `Not changed: ${error.detail}` : String(error);
    return;
  }
  $("password-view").hidden = true;
  if (app.passwordForced) {
    await enter();
  } else {
    leavePassword();
  }
  say("Password changed");
}

async function logout() {
  if (leaseMine()) await del("/bench/lease").catch(() => {});
  await post("/auth/logout").catch(() => {});
  location.reload();
}

// --- header and bench state ------------------------------------------------------------

function leaseMine() {
  return !!(app.me && app.bench && app.bench.lease && app.bench.lease.username === app.me.username);
}

function currentRunId() {
  return app.bench && app.bench.run ? app.bench.run.run_id : null;
}

function showBench(bench) {
  if (!bench) return;
  app.bench = { ...(app.bench || {}), ...bench };
  const state = bench.state || "offline";
  $("hdr-state").textContent = state + (bench.valve_enabled ? " (valve on)" : "");
  $("hdr-state").dataset.state = state;
  const lease = bench.lease;
  $("hdr-lease").textContent = lease ? `${lease.username}${leaseMine() ? " (you)" : ""}` : "free";
  const trip = bench.trip;
  $("hdr-trip").textContent = trip ? `TRIPPED: ${trip.cause || JSON.stringify(trip)}` : "ok";
  $("hdr-trip").dataset.tripped = trip ? "yes" : "no";
  $("hdr-run").textContent = bench.run ? bench.run.run_id.slice(0, 8) : "none";
  const controller = app.bench.controller;
  if (controller) {
    if (document.activeElement !== $("ff-reference")) $("ff-reference").checked = !!(controller.reference_ff && controller.reference_ff.enabled);
    if (document.activeElement !== $("ff-disturbance")) $("ff-disturbance").checked = !!(controller.disturbance_ff && controller.disturbance_ff.enabled);
  }
  const sat = app.bench.configuration && app.bench.configuration.valve && app.bench.configuration.valve.max_command_v;
  if (sat && app.live) app.live.saturationV = sat;
}

function showTiming(timing) {
  if (!timing) return;
  const p99 = timing.period_jitter_us && timing.period_jitter_us.p99;
  $("timing-p99").textContent = typeof p99 === "number" ? p99.toFixed(1) : "–";
  $("timing-late").textContent = timing.late_ticks ?? "–";
}

async function refreshBench() {
  try {
    const bench = await get("/bench");
    showBench(bench);
    showTiming(bench.timing);
  } catch (error) {
    if (error instanceof ApiError && error.status === 401) location.reload();
  }
}

async function renewLease() {
  if (leaseMine()) await post("/bench/lease").catch(() => {});
}

// Abort, without asking, whatever has the valve on: a plan's execution as a whole, a run, or
// an armed bench (the server unloads under control and closes the valve).
function abort() {
  return act("Abort", () => post("/bench/abort"));
}

// --- bench view ------------------------------------------------------------------------

function wireBench() {
  $("take-control").onclick = () => act("Take control", () => post("/bench/lease"));
  $("release-control").onclick = () => act("Release control", () => del("/bench/lease"));
  $("arm").onclick = () => act("Arm", () => post("/bench/arm"));
  $("disarm").onclick = () => act("Disarm", () => post("/bench/disarm"));
  $("reset").onclick = () => act("Reset", () => post("/bench/reset"));
  $("start-run").onclick = () => act("Start run", async () => {
    const id = Number($("run-profile").value);
    if (!id) throw new Error("pick a profile first");
    const run = await post("/runs", { profile_id: id, allow_saturation: $("allow-saturation").checked });
    app.live.clear();
    return run;
  });
  const end = (label, command) => act(label, () => {
    const id = currentRunId();
    if (!id) throw new Error("no run is in progress");
    return post(`/runs/${id}/${command}`);
  });
  $("stop-run").onclick = () => end("Stop", "stop");
  $("abort-run").onclick = abort;
  $("hdr-abort").onclick = abort;
  for (const [id, key] of [["ff-reference", "reference_ff"], ["ff-disturbance", "disturbance_ff"]]) {
    $(id).onchange = async (event) => {
      const enabled = event.target.checked;
      const ok = await act(event.target.parentElement.textContent.trim(), () => put("/bench/controller", { controller: { [key]: { enabled } } }));
      if (ok === undefined) event.target.checked = !enabled;
    };
  }
}

// --- profiles view ---------------------------------------------------------------------

async function loadProfiles() {
  app.profiles = await get("/profiles");
  const groups = [["library", "Library (read-only)"], ["user", "User profiles"]];
  for (const select of [$("run-profile"), $("profile-list")]) {
    const keep = select.value;
    select.replaceChildren(...groups.map(([source, label]) => {
      const group = document.createElement("optgroup");
      group.label = label;
      group.append(...app.profiles.filter((p) => p.source === source).map((p) => new Option(p.name, p.id)));
      return group;
    }).filter((group) => group.children.length));
    if (keep) select.value = keep;
  }
}

// The selected profile at the version chosen in "Version" (the latest unless another is picked).
function selectedProfile() {
  const id = Number($("profile-list").value);
  const p = app.profiles.find((q) => q.id === id) || null;
  return p && app.shownVersion && app.shownVersion.id === p.id ? app.shownVersion : p;
}

function showProfileDetail() {
  const listed = app.profiles.find((q) => q.id === Number($("profile-list").value));
  if (!listed) return;
  if (!app.shownVersion || app.shownVersion.id !== listed.id) {
    app.shownVersion = null;
    $("profile-version").replaceChildren(...listed.versions.map((v) => new Option(`${v}${v === listed.version ? " (latest)" : ""}`, v)));
    $("profile-version").value = String(listed.version);
  }
  const p = selectedProfile();
  const latest = p.version === listed.version;
  $("profile-detail").textContent = `${p.name} — ${p.source}, version ${p.version} of ${listed.versions.length}${latest ? "" : ` (latest: ${listed.version})`}, mode ${p.body.mode || "force"}` + (p.body.description ? `: ${p.body.description}` : "");
  $("profile-detail").dataset.version = String(p.version);
  $("edit-profile").hidden = p.source === "library";
  $("predict-profile").disabled = !latest; // prediction runs on the stored latest version
  $("run-profile").value = String(p.id);
}

async function showVersion() {
  const listed = app.profiles.find((q) => q.id === Number($("profile-list").value));
  if (!listed) return;
  const version = Number($("profile-version").value);
  try {
    app.shownVersion = version === listed.version ? null : await get(`/profiles/${listed.id}?version=${version}`);
    showProfileDetail();
  } catch (error) {
    refusal("Version", error);
  }
}

async function profileSaved(stored) {
  app.shownVersion = null;
  await loadProfiles();
  $("profile-list").value = String(stored.id);
  showProfileDetail();
}

function wireProfiles() {
  const editor = new ProfileEditor({ saved: profileSaved });
  app.editor = editor;
  const withProfile = (action, fn) => () => {
    const p = selectedProfile();
    if (!p) return say(`${action}: select a profile first`, "error");
    fn(p);
  };
  $("new-profile").onclick = () => editor.create();
  $("edit-profile").onclick = withProfile("Edit profile", (p) => editor.edit(p));
  $("copy-profile").onclick = withProfile("Copy to my profiles", (p) => editor.copy(p));
  $("profile-list").onchange = showProfileDetail;
  $("profile-version").onchange = showVersion;
  $("check-profile").onclick = checkProfile;
  $("predict-profile").onclick = predictProfile;
}

async function checkProfile() {
  const p = selectedProfile();
  if (!p) return say("Check feasibility: select a profile first", "error");
  try {
    const result = await post("/profiles/check", { profile: p.body });
    plotLocus(result);
    const worst = result.violations.length ? `; ${result.violations.length} violating interval(s)` : "";
    $("check-summary").textContent = `${result.feasible ? "Feasible" : "NOT feasible: the valve saturates"}; minimum margin ${fmt(result.min_margin, 3)}${worst}`;
    $("check-summary").dataset.feasible = String(result.feasible);
    say("Check feasibility: done");
  } catch (error) {
    refusal("Check feasibility", error);
  }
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
  Plotly.react($("plot-locus"), data, baseLayout("Load locus against saturation", "force (N)", "speed (mm/s)"), { displaylogo: false, responsive: true });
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
    Plotly.react($("plot-predict"), data, layout, { displaylogo: false, responsive: true });
    say("Predict: done");
  } catch (error) {
    refusal("Predict", error);
  }
}

// --- navigation ----------------------------------------------------------------------

function show(view) {
  for (const button of document.querySelectorAll("nav [data-view]")) {
    if (button.dataset.view === view) button.setAttribute("aria-current", "page");
    else button.removeAttribute("aria-current");
  }
  for (const section of document.querySelectorAll(".view")) section.hidden = section.id !== `view-${view}`;
  if (view === "runs") loadRuns();
  if (view === "design") loadDesign();
  if (view === "profiles") loadProfiles().then(showProfileDetail);
  if (view === "plans") showPlans();
  if (view === "users") loadUsers();
  window.dispatchEvent(new Event("resize")); // responsive plots in a newly shown view
}

// --- start ---------------------------------------------------------------------------

$("login-form").addEventListener("submit", login);
$("logout").onclick = logout;
$("change-password").onclick = () => askPassword(false);
$("password-form").addEventListener("submit", changePassword);
$("password-cancel").onclick = leavePassword;
for (const button of document.querySelectorAll("nav [data-view]")) button.onclick = () => show(button.dataset.view);
wireBench();
wireProfiles();
wireRuns();
wireDesign();
wirePlans({ openRun: (id) => { show("runs"); openRun(id); } });
wireUsers();
// Leaving the page lets go of the bench (the lease would expire anyway without renewals).
window.addEventListener("pagehide", () => { if (leaseMine()) fetch(`${API}/bench/lease`, { method: "DELETE", keepalive: true, credentials: "same-origin" }); });
get("/auth/me").then(enter, () => $("login-username").focus());
