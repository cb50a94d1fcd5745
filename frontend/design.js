// The design view: the bench's parameters, open- and closed-loop Bode plots per direction,
// the linear design figures of thesis table 4-2 and the loading-limit table.
import { get } from "./api.js";
import { baseLayout } from "./live.js";
import { $, refusal, fmt, fillTable, el, PLOT_CONFIG } from "./ui.js";

// Key-name suffixes and the units they mean, longest first (the configuration's convention).
const UNIT_SUFFIXES = [
  ["_mm2_per_s5", "mm²/s⁵"], ["_v_per_mm_s", "V/(mm/s)"], ["_n_s_per_mm", "N·s/mm"], ["_v_s_per_n", "V·s/N"],
  ["_mm_per_count", "mm/count"], ["_mpa_per_v", "MPa/V"], ["_n_per_mm", "N/mm"], ["_n_per_v", "N/V"],
  ["_v_per_n", "V/N"], ["_v_per_v", "V/V"], ["_n_per_s", "N/s"], ["_l_min", "L/min"], ["_mm_s", "mm/s"],
  ["_mm2", "mm²"], ["_mpa", "MPa"], ["_kg", "kg"], ["_hz", "Hz"], ["_mm", "mm"], ["_deg", "deg"],
  ["_db", "dB"], ["_counts", "counts"], ["_s", "s"], ["_v", "V"], ["_n", "N"],
];

export function splitUnit(key) {
  for (const [suffix, unit] of UNIT_SUFFIXES) {
    if (key.endsWith(suffix) && key.length > suffix.length) return [key.slice(0, -suffix.length).replaceAll("_", " "), unit];
  }
  return [key.replaceAll("_", " "), ""];
}

// Rows [parameter, value, unit] of one section; nested sections become "sub · parameter".
function parameterRows(section, prefix = "") {
  const rows = [];
  for (const [key, value] of Object.entries(section)) {
    if (value && typeof value === "object" && !Array.isArray(value)) {
      rows.push(...parameterRows(value, `${prefix}${key.replaceAll("_", " ")} · `));
    } else {
      const [name, unit] = splitUnit(key);
      rows.push([`${prefix}${name}`, value, unit]);
    }
  }
  return rows;
}

function showParameters(configuration) {
  const box = $("design-params");
  box.replaceChildren(el("h3", {}, `Bench parameters: ${configuration.name}`));
  for (const [section, values] of Object.entries(configuration)) {
    if (!values || typeof values !== "object") continue;
    const table = el("table", { "aria-label": `Bench parameters: ${section.replaceAll("_", " ")}`, class: "params" });
    fillTable(table, ["parameter", "value", "unit"], parameterRows(values));
    table.prepend(el("caption", {}, section.replaceAll("_", " ")));
    box.append(table);
  }
}

const FIGURES = [
  ["bandwidth_hz", "-3 dB bandwidth (Hz)"],
  ["phase_margin_deg", "phase margin (deg)"],
  ["gain_margin_db", "gain margin (dB)"],
  ["gain_crossover_hz", "gain crossover (Hz)"],
  ["dual_ten_magnitude_hz", "dual-ten bandwidth, 1 dB (Hz)"],
  ["dual_ten_phase_hz", "dual-ten bandwidth, 10° (Hz)"],
  ["velocity_error_constant_1_s", "velocity error constant Kv (1/s)"],
];

function showFigures(linear) {
  const rows = FIGURES.map(([key, label]) => [label, linear.extension.closed_loop[key], linear.retraction.closed_loop[key]]);
  rows.push(["no-load maximum speed (mm/s)", linear.max_speed_mm_s.extension, linear.max_speed_mm_s.retraction]);
  fillTable($("design-figures"), [`closed loop, Kp = ${linear.kp_v_per_n} V/N, I/O delay ${fmt(linear.io_delay_s * 1e3)} ms`, "extension", "retraction"], rows);
}

function showLimits(limits) {
  fillTable($("design-limits"), ["force amplitude (N)", "highest sine frequency (Hz)"], limits.limits.map((row) => [row.amplitude_n, row.max_frequency_hz]));
  $("design-limits-note").textContent = `At a test-article speed of ${limits.test_speed_mm_s} mm/s; friction and inertia ${limits.friction_and_inertia_included ? "included" : "not included"}.`;
}

function plotBode(bode) {
  const styles = { extension: "#2563eb", retraction: "#b45309" };
  const data = [];
  for (const direction of ["extension", "retraction"]) {
    for (const loop of ["open_loop", "closed_loop"]) {
      const response = bode[`${direction}_${loop}`];
      const name = `${direction}, ${loop.replace("_", " ")}`;
      const line = { color: styles[direction], dash: loop === "open_loop" ? "dash" : "solid", width: 1.5 };
      data.push({ type: "scatter", mode: "lines", name, legendgroup: name, x: bode.freq_hz, y: response.gain_db, line });
      data.push({ type: "scatter", mode: "lines", name: `${name} phase`, legendgroup: name, showlegend: false, x: bode.freq_hz, y: response.phase_deg, yaxis: "y2", line });
    }
  }
  const layout = baseLayout(`Bode plots of the linear model, Kp = ${bode.kp_v_per_n} V/N, I/O delay ${fmt(bode.io_delay_s * 1e3)} ms`, "frequency (Hz)", "gain (dB)");
  layout.xaxis = { ...layout.xaxis, type: "log", anchor: "y2" };
  layout.yaxis.domain = [0.53, 1];
  layout.yaxis2 = { title: { text: "phase (deg)" }, domain: [0, 0.47], anchor: "x" };
  layout.legend = { orientation: "v", x: 1.01, y: 1 };
  layout.margin.r = 220;
  Plotly.react($("plot-bode"), data, layout, PLOT_CONFIG);
}

const limitsPath = () => `/analysis/limits?${new URLSearchParams({ amplitudes_n: $("design-amplitudes").value.trim(), test_speed_mm_s: $("design-test-speed").value.trim() || "0" })}`;

export async function loadDesign() {
  try {
    const [bench, linear, limits, bode] = await Promise.all([get("/bench"), get("/analysis/linear"), get(limitsPath()), get("/analysis/bode")]);
    showParameters(bench.configuration);
    showFigures(linear);
    showLimits(limits);
    plotBode(bode);
  } catch (error) {
    refusal("Design", error);
  }
}

export function wireDesign() {
  $("design-limits-form").onsubmit = async (event) => {
    event.preventDefault();
    try {
      showLimits(await get(limitsPath()));
    } catch (error) {
      refusal("Loading limits", error);
    }
  };
}
