// The Plans view: test plans (list, a JSON editor, save, start) and the execution view that
// follows a plan's progress: its steps are fetched (GET /executions/{id}) when the stream's
// `execution` moves on (state, step) or the bench's run changes, never on a timer; the
// header links to the execution the frames carry.
import { ApiError, API, get, post, put } from "./api.js";
import { $, say, refusal, el, fieldErrors, headerLink } from "./ui.js";
import { subscribe } from "./store.js";
import { go, href, record } from "./router.js";

const LIVE_STATES = ["running", "paused"];
const NEW_PLAN = {
  name: "New plan",
  description: "",
  on_failure: "stop",
  steps: [{
    name: "Sine 2 kN at 2 Hz",
    profile: { name: "plan sine 2 kN 2 Hz", fade_in_s: 0.5, fade_out_s: 0.5, reference: [{ type: "sine", duration_s: 5, amplitude: 2000, freq_hz: 2 }] },
    criteria: [{ metric: "rms_error_n", upper: 50 }, { metric: "saturated_fraction", equals: 0 }],
  }],
};

const plans = {
  list: [],
  planId: null,        // the plan in the editor (null: a new plan)
  execution: null,     // the execution shown (ExecutionOut)
};

const isLive = (execution) => !!execution && LIVE_STATES.includes(execution.state);

// The stream's `execution` (null when none is going on) and the bench's run: the header's
// link, and the shown execution fetched again when it moved on or ended.
function followStream(state, previous) {
  const e = state.execution, before = previous.execution;
  const header = $("hdr-plan");
  headerLink("hdr-plan", e ? describeFramed(e) : "", e ? href("executions", e.id) : "");
  header.dataset.state = e ? e.state : "none";
  const shown = plans.execution;
  const runId = (bench) => (bench && bench.run ? bench.run.run_id : null);
  if (before && (!e || e.id !== before.id)) {  // it ended: its verdict, and the list's
    if (shown && shown.id === before.id) loadExecution(before.id);
    if (!$("view-plans").hidden) loadExecutions();
  }
  if (!e) return;
  const moved = !before || before.id !== e.id || before.state !== e.state || before.current !== e.current || runId(state.bench) !== runId(previous.bench);
  if (moved && (!shown || shown.id === e.id || (isLive(e) && !isLive(shown)))) loadExecution(e.id);
}

function describeFramed(e) {
  const step = e.current === null || e.current === undefined ? "" : `: step ${e.current + 1}/${e.total} ${e.step_name}${e.repeat_index ? ` (repeat ${e.repeat_index + 1})` : ""}`;
  return `${e.plan_name}${step}, ${e.state}${e.state === "paused" && e.message ? ` — ${e.message}` : ""}`;
}

export function wirePlans() {
  $("plan-list").onchange = () => go("plans", $("plan-list").value);
  $("plan-new").onclick = () => { record("plans"); edit(null, NEW_PLAN); };
  $("plan-save").onclick = savePlan;
  $("plan-start").onclick = startPlan;
  $("execution-continue").onclick = () => command("continue", "Continue");
  $("execution-abort").onclick = () => command("abort", "Abort plan");
  $("refresh-executions").onclick = loadExecutions;
  subscribe(followStream);
}

/** The Plans view; `kind` and `id` from the address: a plan in the editor, or an execution. */
export async function showPlans(kind = null, id = null) {
  await Promise.all([loadPlans(), loadExecutions()]);
  if (kind === "plans" && Number(id) !== plans.planId) selectPlan(Number(id));
  else if (kind === "executions") loadExecution(Number(id));
  if (plans.planId === null && !$("plan-editor").value) {
    if (plans.list.length) selectPlan(plans.list[0].id);
    else edit(null, NEW_PLAN);
  }
}

// --- plans: list, editor, save -----------------------------------------------------------

async function loadPlans() {
  try {
    plans.list = await get("/plans");
    $("plan-list").replaceChildren(...plans.list.map((p) => new Option(`${p.name} (v${p.version})`, p.id)));
    if (plans.planId !== null) $("plan-list").value = String(plans.planId);
  } catch (error) {
    refusal("Plans", error);
  }
}

function selectPlan(id) {
  const plan = plans.list.find((p) => p.id === id);
  if (plan) edit(plan, plan.body);
  else say(`Plan ${id}: not found`, "error");
}

function edit(plan, body) {
  plans.planId = plan ? plan.id : null;
  $("plan-editor").value = JSON.stringify(body, null, 2);
  $("plan-editing").textContent = plan ? `Editing ${plan.name}, version ${plan.version} of ${plan.versions.length}; Save makes version ${Math.max(...plan.versions) + 1}.` : "A new plan: Save stores it.";
  $("plan-start").disabled = !plan;
  showErrors([]);
  if (plan) $("plan-list").value = String(plan.id);
  else $("plan-list").selectedIndex = -1;
}

// The editor's problems, each with where it is: JSON syntax, or the API's 422 loc and msg.
function showErrors(items) {
  $("plan-errors").replaceChildren(...items.map((text) => Object.assign(document.createElement("li"), { textContent: text })));
  $("plan-editor").setAttribute("aria-invalid", String(items.length > 0));
}

async function savePlan() {
  let body;
  try {
    body = JSON.parse($("plan-editor").value);
  } catch (error) {
    showErrors([`not valid JSON: ${error.message}`]);
    return say("Save plan: the plan is not valid JSON", "error");
  }
  try {
    const saved = plans.planId === null ? await post("/plans", body) : await put(`/plans/${plans.planId}`, body);
    plans.planId = saved.id;
    await loadPlans();
    edit(saved, saved.body);
    record("plans", saved.id);
    say(`Save plan: ${saved.name} version ${saved.version} saved`);
  } catch (error) {
    if (error instanceof ApiError && error.status === 422) showErrors(fieldErrors(error, "plan"));
    refusal("Save plan", error);
  }
}

async function startPlan() {
  if (plans.planId === null) return say("Start plan: save the plan first", "error");
  try {
    const execution = await post(`/plans/${plans.planId}/executions`, { version: null });
    say(`Start plan: ${execution.plan_name} started`);
    showExecution(execution);
    record("executions", execution.id);
    loadExecutions();
  } catch (error) {
    refusal("Start plan", error);
  }
}

// --- executions: list, the one followed, its commands ----------------------------------------

async function loadExecutions() {
  try {
    const executions = await get("/executions?limit=10");
    const body = $("executions-table").tBodies[0];
    body.replaceChildren();
    for (const e of executions) {
      const row = body.insertRow();
      row.dataset.state = e.state;
      row.insertCell().append(el("a", { href: href("executions", e.id), "aria-label": `Open execution ${e.id} of ${e.plan_name}` }, `${e.plan_name} #${e.id}`));
      row.insertCell().textContent = e.state;
      row.insertCell().textContent = e.verdict || "–";
      row.insertCell().textContent = e.started_at ? new Date(e.started_at).toLocaleString() : "–";
    }
    if (!plans.execution && executions.length && isLive(executions[0])) showExecution(executions[0]);
  } catch (error) {
    refusal("Executions", error);
  }
}

async function loadExecution(id) {
  try {
    showExecution(await get(`/executions/${id}`));
  } catch (error) {
    refusal("Execution", error);
  }
}

async function command(verb, label) {
  const e = plans.execution;
  if (!e) return;
  try {
    showExecution(await post(`/executions/${e.id}/${verb}`));
    say(`${label}: done`);
  } catch (error) {
    refusal(label, error);
  }
}

function showExecution(e) {
  plans.execution = e;
  $("execution").hidden = false;
  $("execution").dataset.state = e.state;
  $("execution-title").textContent = `${e.plan_name} (version ${e.plan_version}), execution #${e.id} by ${e.operator}`;
  const verdict = $("execution-verdict");
  verdict.textContent = e.verdict ? `Verdict: ${e.verdict.toUpperCase()}` : `State: ${e.state}`;
  verdict.dataset.verdict = e.verdict || "none";
  $("execution-message").textContent = e.message || "";
  $("execution-continue").hidden = e.state !== "paused";
  $("execution-abort").hidden = !isLive(e);
  $("execution-report").href = `${API}/executions/${e.id}/report`;
  $("execution-report").setAttribute("download", `execution-${e.id}.html`);
  const body = $("execution-steps").tBodies[0];
  body.replaceChildren();
  for (const step of e.steps) {
    const row = body.insertRow();
    row.dataset.state = step.state;
    if (step.index === e.current) row.setAttribute("aria-current", "step");
    row.insertCell().textContent = String(step.index + 1);
    row.insertCell().textContent = step.name + (step.repeat_index ? ` (repeat ${step.repeat_index + 1})` : "");
    row.insertCell().textContent = step.state;
    const run = row.insertCell();
    if (step.run_id) {
      const open = el("a", { href: href("runs", step.run_id), "aria-label": `Open run ${step.run_id.slice(0, 8)} of step ${step.index + 1}` }, step.run_id.slice(0, 8));
      run.append(open, step.run_state ? ` ${step.run_state}` : "");
    } else {
      run.textContent = "–";
    }
    const measured = row.insertCell();
    const list = document.createElement("ul");
    list.className = "measurements";
    for (const m of step.measurements) {
      const item = Object.assign(document.createElement("li"), { textContent: m.text });
      item.dataset.passed = String(m.passed);
      list.append(item);
    }
    measured.append(list);
    if (step.message) measured.append(Object.assign(document.createElement("p"), { className: "step-message", textContent: step.message }));
  }
}
