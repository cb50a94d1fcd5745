// The campaigns view: start a Monte Carlo or sizing study from its specification, follow its
// progress from the stream's live jobs (each campaign read once more when its job leaves them),
// cancel it, and read one: pass probability per profile, a histogram, the sensitivities (rank correlation and first-order index) and the
// parameters against a chosen metric, a sizing study's designs and Pareto front; CSV and report links.
import { API, ApiError, get, post } from "./api.js";
import { subscribe } from "./store.js";
import { $, PLOT_CONFIG, el, fieldErrors, fillTable, fmt, refusal, say } from "./ui.js";
import { go, href } from "./router.js";

const LIVE = new Set(["queued", "running"]);
const PAGE = 1000;  // samples per GET /campaigns/{id}/samples (its most)
const COLOURS = { pass: "seagreen", fail: "firebrick" };

// A small study on the shipped library: supply and flow-gain tolerances against the 3 kN 5 Hz loading.
const EXAMPLE = {
  name: "supply and flow gain tolerance",
  parameters: {
    "supply.pressure_mpa": { distribution: "uniform", tolerance: "±5 %" },
    "valve.rated_flow_l_min": { distribution: "uniform", tolerance: "±10 %" },
  },
  seed: 1,
  samples: 20,
  profiles: ["thesis/loading-3kn-5hz"],
  criteria: [{ metric: "saturated_fraction", upper: 0 }, { metric: "rms_error_n", upper: 160 }],
};

let campaigns = [];   // GET /campaigns, newest first, with live progress folded in
let shown = null;     // the campaign open: its GET /campaigns/{id}
let samples = [];     // its stored samples

const passText = (c) => (c.summary && c.summary.pass_probability !== null ? fmt(c.summary.pass_probability, 3) : "–");

function fillList() {
  const rows = campaigns.map((c) => el("tr", { "data-id": String(c.id) },
    el("td", {}, el("a", { href: href("campaigns", c.id) }, `${c.id} ${c.name}`)),
    el("td", {}, c.kind),
    el("td", {}, c.state),
    el("td", {}, el("progress", { max: 1, value: c.progress, "aria-label": `progress of ${c.name}` }), ` ${c.samples_done}/${c.samples_total}`),
    el("td", {}, passText(c))));
  $("campaigns-table").tBodies[0].replaceChildren(...rows);
}

async function loadList() {
  campaigns = await get("/campaigns");
  fillList();
}

export async function showCampaigns(id) {
  if (!$("campaign-spec").value) $("campaign-spec").value = JSON.stringify(EXAMPLE, null, 2);
  try {
    await loadList();
    if (id === null) {
      shown = null;
      $("campaign-detail").hidden = true;
    } else {
      await open(Number(id));
    }
  } catch (error) {
    refusal("Campaigns", error);
  }
}

async function open(id) {
  const campaign = await get(`/campaigns/${id}`);
  samples = [];
  showCampaign(campaign);
  if (!LIVE.has(campaign.state)) await showResults();
}

function showCampaign(campaign) {
  shown = campaign;
  const live = LIVE.has(campaign.state);
  $("campaign-detail").hidden = false;
  $("campaign-title").textContent = `Campaign ${campaign.id}: ${campaign.name} (${campaign.kind === "sizing" ? "sizing study" : "Monte Carlo"})`;
  const note = live ? campaign.message : campaign.error;
  $("campaign-status").textContent = `${campaign.state}: ${campaign.samples_done}/${campaign.samples_total} samples${note ? `: ${note}` : ""}`;
  $("campaign-progress").value = campaign.progress;
  $("campaign-cancel").disabled = !live;
  $("campaign-csv").href = `${API}/campaigns/${campaign.id}/samples.csv`;
  $("campaign-parquet").href = `${API}/campaigns/${campaign.id}/samples.parquet`;
  $("campaign-report").href = `${API}/campaigns/${campaign.id}/report`;
  if (live) $("campaign-results").hidden = true;
}

// Every stored sample, a page at a time, then the plots.
async function showResults() {
  const id = shown.id;
  const read = [];
  for (let total = Infinity; read.length < total;) {
    const page = await get(`/campaigns/${id}/samples?offset=${read.length}&limit=${PAGE}`);
    if (!page.samples.length) break;
    total = page.total;
    read.push(...page.samples);
  }
  if (!shown || shown.id !== id || !shown.summary) return;
  samples = read;
  const summary = shown.summary;
  fillTable($("campaign-profiles"), ["profile", "passed", "pass probability", "95 % low", "95 % high"],
    [["all profiles", summary.passed, summary.pass_probability, ...summary.pass_probability_ci95],
      ...Object.entries(summary.profiles || {}).map(([label, p]) => [label, p.passed, p.pass_probability, ...p.pass_probability_ci95])]);
  const metrics = Object.keys(summary.metrics);
  const graded = new Set((shown.spec.criteria || []).map((c) => c.metric));
  const kept = $("campaign-metric").value;
  $("campaign-metric").replaceChildren(...metrics.map((name) => new Option(name, name)));
  $("campaign-metric").value = metrics.includes(kept) ? kept : metrics.find((name) => graded.has(name.split(":").pop())) || metrics[0] || "";
  $("campaign-results").hidden = false;
  $("campaign-sizing").hidden = !summary.designs;
  await plotPass(summary);
  await plotMetric();
  if (summary.designs) await plotDesigns(summary);
}

const layout = (x, y, extra = {}) => ({ margin: { l: 60, r: 10, t: 30, b: 50 }, xaxis: { title: { text: x } }, yaxis: { title: { text: y } }, ...extra });

function plotPass(summary) {
  const profiles = Object.entries(summary.profiles || {});
  const p = profiles.map(([, v]) => v.pass_probability);
  const trace = {
    type: "bar", x: profiles.map(([label]) => label), y: p,
    error_y: { type: "data", symmetric: false, array: profiles.map(([, v], i) => (p[i] === null ? null : v.pass_probability_ci95[1] - p[i])),
      arrayminus: profiles.map(([, v], i) => (p[i] === null ? null : p[i] - v.pass_probability_ci95[0])) },
  };
  return Plotly.react($("campaign-pass"), [trace], layout("profile", "pass probability (95 % CI)", { yaxis: { range: [0, 1], title: { text: "pass probability (95 % CI)" } } }), PLOT_CONFIG);
}

// The histogram, the sensitivity bars and one scatter per parameter for the metric picked.
async function plotMetric() {
  const metric = $("campaign-metric").value;
  if (!metric) return;
  const graded = samples.filter((s) => s.verdict in COLOURS);
  const params = Object.keys(shown.summary.sensitivity[metric] || {});
  const histogram = Object.entries(COLOURS).map(([verdict, color]) => ({
    type: "histogram", name: verdict, marker: { color }, x: graded.filter((s) => s.verdict === verdict).map((s) => s.metrics[metric]),
  }));
  await Plotly.react($("campaign-histogram"), histogram, layout(metric, "samples", { barmode: "stack", title: { text: "histogram" } }), PLOT_CONFIG);
  const rho = params.map((key) => shown.summary.sensitivity[metric][key]);
  const index = params.map((key) => (shown.summary.sensitivity_index?.[metric] || {})[key] ?? null);
  await Plotly.react($("campaign-sensitivity"),
    [{ type: "bar", name: "rank correlation", x: params, y: rho }, { type: "bar", name: "first-order index (share of variance)", x: params, y: index }],
    layout("parameter", "rank correlation / first-order index",
      { barmode: "group", yaxis: { range: [-1, 1], title: { text: "rank correlation / first-order index" } }, title: { text: `sensitivity of ${metric}` } }), PLOT_CONFIG);
  const scatter = params.map((key, i) => ({
    type: "scatter", mode: "markers", name: key, xaxis: i ? `x${i + 1}` : "x", yaxis: "y",
    x: graded.map((s) => s.parameters[key]), y: graded.map((s) => s.metrics[metric]),
    text: graded.map((s) => s.design || `sample ${s.index}`), marker: { color: graded.map((s) => COLOURS[s.verdict]), size: 6 },
  }));
  const axes = Object.fromEntries(params.map((key, i) => [i ? `xaxis${i + 1}` : "xaxis", { title: { text: key } }]));
  await Plotly.react($("campaign-scatter"), scatter,
    { margin: { l: 60, r: 10, t: 30, b: 50 }, showlegend: false, grid: { rows: 1, columns: Math.max(params.length, 1), pattern: "coupled" },
      yaxis: { title: { text: metric } }, ...axes }, PLOT_CONFIG);
}

function plotDesigns(summary) {
  const front = new Set(summary.pareto);
  fillTable($("campaign-designs"), ["design", "cost", "margin", "verdict", "failed profiles", "Pareto front"],
    summary.designs.map((d) => [d.design, d.cost, d.margin, d.passed ? "pass" : "fail", d.failed_profiles.join(", "), front.has(d.index) ? "yes" : ""]));
  const onFront = summary.designs.filter((d) => front.has(d.index)).sort((a, b) => a.cost - b.cost);
  const traces = [
    { type: "scatter", mode: "markers", name: "designs", x: summary.designs.map((d) => d.cost), y: summary.designs.map((d) => d.margin),
      text: summary.designs.map((d) => d.design), marker: { size: 8, color: summary.designs.map((d) => COLOURS[d.passed ? "pass" : "fail"]) } },
    { type: "scatter", mode: "lines+markers", name: "Pareto front", x: onFront.map((d) => d.cost), y: onFront.map((d) => d.margin),
      text: onFront.map((d) => d.design), line: { color: "royalblue" }, marker: { size: 12, symbol: "circle-open" } },
  ];
  return Plotly.react($("campaign-pareto"), traces, layout("cost proxy", "least feasibility margin"), PLOT_CONFIG);
}

// The stream's live jobs carry each running campaign's progress; a job that leaves them has ended.
const listed = new Set();  // campaign jobs seen in the stream: one started elsewhere reloads the list once
subscribe((state, previous) => {
  if ($("view-campaigns").hidden) return;
  const live = new Map(state.jobs.filter((j) => j.kind === "campaign").map((j) => [j.id, j]));
  const known = new Set(campaigns.map((c) => c.job_id));
  const unknown = [...live.keys()].filter((id) => !known.has(id) && !listed.has(id));
  for (const id of unknown) listed.add(id);
  if (unknown.length) loadList().catch((error) => refusal("Campaigns", error));
  const before = new Set((previous.jobs || []).map((j) => j.id));
  let changed = false;
  for (const [i, c] of campaigns.entries()) {
    const job = live.get(c.job_id);
    if (job && LIVE.has(c.state)) {
      const done = Math.round(job.progress * c.samples_total);
      const now = job.state === "running" ? "running" : c.state;
      if (done !== c.samples_done || job.message !== c.message || now !== c.state) {
        campaigns[i] = { ...c, state: now, samples_done: done, progress: job.progress, message: job.message };
        changed = true;
        if (shown && shown.id === c.id) showCampaign(campaigns[i]);
      }
    } else if (!job && before.has(c.job_id)) {
      get(`/campaigns/${c.id}`).then((ended) => {
        campaigns = campaigns.map((x) => (x.id === ended.id ? ended : x));
        fillList();
        if (shown && shown.id === ended.id) {
          showCampaign(ended);
          return showResults();
        }
        return undefined;
      }).catch((error) => refusal("Campaign", error));
    }
  }
  if (changed) fillList();
});

function showErrors(items) {
  $("campaign-errors").replaceChildren(...items.map((text) => el("li", {}, text)));
  $("campaign-spec").setAttribute("aria-invalid", String(items.length > 0));
}

async function start(event) {
  event.preventDefault();
  let spec;
  try {
    spec = JSON.parse($("campaign-spec").value);
  } catch (error) {
    showErrors([`not valid JSON: ${error.message}`]);
    return say("Start campaign: the specification is not valid JSON", "error");
  }
  try {
    const started = await post("/campaigns", spec);
    showErrors([]);
    say(`Campaign started: ${started.name}`);
    campaigns = [started, ...campaigns.filter((c) => c.id !== started.id)];
    fillList();
    if (!go("campaigns", started.id)) await open(started.id);
  } catch (error) {
    if (error instanceof ApiError && error.status === 422) showErrors(fieldErrors(error, "specification"));
    refusal("Start campaign", error);
  }
  return undefined;
}

export function wireCampaigns() {
  $("campaign-form").addEventListener("submit", start);
  $("campaign-metric").onchange = () => plotMetric().catch((error) => refusal("Campaign", error));
  $("campaign-cancel").onclick = () => post(`/campaigns/${shown.id}/cancel`).then((c) => {
    showCampaign(c);
    say(`Cancel asked: campaign ${c.id}`);
  }, (error) => refusal("Cancel campaign", error));
}
