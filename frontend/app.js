// The operator console: login, the status header, the bench view and the views' addresses.
// The bench, its run and the plan execution come from the stream's frames (store.js); REST
// is used to act and to load what the stream does not carry.
import { ApiError, get, post, put, del, request, API } from "./api.js";
import { LiveView } from "./live.js";
import { $, say, refusal, headerLink } from "./ui.js";
import { loadRuns, openRun, wireRuns } from "./runs.js";
import { loadDesign, wireDesign } from "./design.js";
import { loadIdentify, wireIdentify } from "./identify.js";
import { loadCompensate, wireCompensate } from "./compensate.js";
import { compensatorSettings, showCompensators, wireCompensators } from "./compensators.js";
import { showCampaigns, wireCampaigns } from "./campaigns.js";
import { showPlans, wirePlans } from "./plans.js";
import { chosenDrive, loadProfiles, setBench, showProfiles, wireProfiles } from "./profiles.js";
import { loadUsers, wireUsers } from "./users.js";
import { current, fromFrame, markStale, subscribe } from "./store.js";
import { go, href, parse } from "./router.js";

const LEASE_RENEW_MS = 10000;

const app = {
  me: null,
  live: null,
  passwordForced: false,  // the password form is shown because the password must be changed
};

// --- actions -------------------------------------------------------------------------

async function act(action, fn) {
  say(`${action}…`);
  try {
    const result = await fn();
    say(`${action}: done`);  // the frames that follow show what it changed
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
  if (!app.live) {
    app.live = new LiveView({
      onFrame: (frame) => { fromFrame(frame); $("frame-count").textContent = app.live.frames; },
      onDown: streamDown,
    });
    subscribe(showBench);
    app.live.render();
    app.live.start();
    setInterval(renewLease, LEASE_RENEW_MS);
    window.addEventListener("hashchange", route);
  }
  route();  // the address the page was opened with, login or not
  // The bench's configuration (the valve's saturation band) is not in the frames: read once.
  get("/bench").then((bench) => {
    app.live.saturationV = bench.configuration.valve.max_command_v;
    setBench(bench.configuration.name);
  }, () => {});
  await loadProfiles().catch((error) => refusal("Profiles", error));
}

// The stream dropped: the header is stale until the next frame; an ended session shows the login.
function streamDown() {
  markStale();
  get("/auth/me").catch((error) => { if (error instanceof ApiError && error.status === 401) location.reload(); });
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
  const bench = current().bench;
  return !!(app.me && bench && bench.lease && bench.lease.username === app.me.username);
}

function currentRunId() {
  const bench = current().bench;
  return bench && bench.run ? bench.run.run_id : null;
}

const tripText = (trip) => `${trip.cause || "tripped"}${trip.message ? `: ${trip.message}` : ""}`;

function showBench(state, previous) {
  const bench = state.bench || {};
  const name = bench.state || "offline";
  $("status-bar").dataset.stale = state.stale ? "yes" : "no";
  $("hdr-state").textContent = name + (bench.valve_enabled ? " (valve on)" : "") + (state.stale ? " (stale: no live data)" : "");
  $("hdr-state").dataset.state = name;
  const lease = bench.lease;
  $("hdr-lease").textContent = lease ? `${lease.username}${leaseMine() ? " (you)" : ""}` : "free";
  const trip = bench.trip;
  $("hdr-trip").textContent = trip ? `TRIPPED: ${tripText(trip)}` : "ok";
  $("hdr-trip").dataset.tripped = trip ? "yes" : "no";
  announceTrip(trip, previous.bench && previous.bench.trip);
  // Closing the valve is offered while it is on, and while the stream cannot say that it is off.
  $("hdr-valve-off").disabled = !bench.valve_enabled && !state.stale;
  headerLink("hdr-run", bench.run ? bench.run.run_id.slice(0, 8) : "", bench.run ? href("runs", bench.run.run_id) : "");
  const controller = bench.controller;
  if (controller) {
    if (document.activeElement !== $("ff-reference")) $("ff-reference").checked = !!(controller.reference_ff && controller.reference_ff.enabled);
    if (document.activeElement !== $("ff-disturbance")) $("ff-disturbance").checked = !!(controller.disturbance_ff && controller.disturbance_ff.enabled);
    showCompensators(controller, app.live);
  }
  showTiming(state.timing);
}

// Screen readers hear a trip at once (an assertive live region), once per trip.
function announceTrip(trip, before) {
  const same = trip && before && trip.cause === before.cause && trip.tick === before.tick;
  if (same) return;
  $("trip-alert").textContent = trip ? `Bench tripped: ${tripText(trip)}` : "";
}

function showTiming(timing) {
  if (!timing) return;
  const p99 = timing.period_jitter_us && timing.period_jitter_us.p99;
  $("timing-p99").textContent = typeof p99 === "number" ? p99.toFixed(1) : "–";
  $("timing-late").textContent = timing.late_ticks ?? "–";
}

async function renewLease() {
  if (leaseMine()) await post("/bench/lease/renew").catch(() => {});
}

// Abort, without asking, whatever has the valve on: a plan's execution as a whole, a run, or
// an armed bench (the server unloads under control and closes the valve).
function abort() {
  return act("Abort", () => post("/bench/abort"));
}

// Close the valve at once, without asking: a run or plan is aborted, an unload ends where it is.
function closeValve() {
  return act("Close valve", () => post("/bench/valve-off"));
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
    const drive = chosenDrive();
    // The compensators switched in the console before the run stay as they are for it.
    const controller = compensatorSettings(current().bench && current().bench.controller);
    return post("/runs", { profile_id: id, allow_saturation: $("allow-saturation").checked, controller, ...(drive ? { drive_id: drive } : {}) });
  });
  const end = (label, command) => act(label, () => {
    const id = currentRunId();
    if (!id) throw new Error("no run is in progress");
    return post(`/runs/${id}/${command}`);
  });
  $("stop-run").onclick = () => end("Stop", "stop");
  $("abort-run").onclick = abort;
  $("hdr-abort").onclick = abort;
  $("hdr-valve-off").onclick = closeValve;
  for (const [id, key] of [["ff-reference", "reference_ff"], ["ff-disturbance", "disturbance_ff"]]) {
    $(id).onchange = async (event) => {
      const enabled = event.target.checked;
      const ok = await act(event.target.parentElement.textContent.trim(), () => put("/bench/controller", { controller: { [key]: { enabled } } }));
      if (ok === undefined) event.target.checked = !enabled;
    };
  }
}

// --- views and their addresses ----------------------------------------------------------

// Show the view and object the address names (#/runs/<id>, ...; see router.js).
function route() {
  const { view, kind, id } = parse(location.hash);
  for (const button of document.querySelectorAll("nav [data-view]")) {
    if (button.dataset.view === view) button.setAttribute("aria-current", "page");
    else button.removeAttribute("aria-current");
  }
  for (const section of document.querySelectorAll(".view")) section.hidden = section.id !== `view-${view}`;
  if (view === "runs") {
    loadRuns();
    if (kind === "runs") openRun(id);
    else $("run-detail").hidden = true;
  }
  if (view === "design") loadDesign();
  if (view === "profiles") showProfiles(kind === "profiles" ? id : null);
  if (view === "plans") showPlans(kind, id);
  if (view === "identify") loadIdentify(app.me);
  if (view === "compensate") loadCompensate();
  if (view === "campaigns") showCampaigns(kind === "campaigns" ? id : null);
  if (view === "users") loadUsers();
  window.dispatchEvent(new Event("resize")); // responsive plots in a newly shown view
}

// --- start ---------------------------------------------------------------------------

$("login-form").addEventListener("submit", login);
$("logout").onclick = logout;
$("change-password").onclick = () => askPassword(false);
$("password-form").addEventListener("submit", changePassword);
$("password-cancel").onclick = leavePassword;
for (const button of document.querySelectorAll("nav [data-view]")) button.onclick = () => { if (!go(button.dataset.view)) route(); };
wireBench();
wireCompensators();
wireProfiles();
wireRuns();
wireDesign();
wirePlans();
wireUsers();
wireIdentify();
wireCompensate();
wireCampaigns();
// Leaving the page lets go of the bench (the lease would expire anyway without renewals).
window.addEventListener("pagehide", () => { if (leaseMine()) fetch(`${API}/bench/lease`, { method: "DELETE", keepalive: true, credentials: "same-origin" }); });
get("/auth/me").then(enter, () => $("login-username").focus());
