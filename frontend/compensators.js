// The online compensators' switches in the bench view: amplitude-phase control (sines, sweeps)
// and peak-valley control (cyclic profiles), each with its main limits. They are exclusive:
// switching one on switches the other off in the same request, and the note says so. A change
// goes to PUT /bench/controller, before a run or during one; a 422 is shown beside the field it
// names. The fields follow the settings in force, as the stream's frames carry them.
import { ApiError, put } from "./api.js";
import { $, el, refusal, say } from "./ui.js";

// Settings key, switch label, limits [field, label, hint, step]; their bounds are the server's (a 422 states them).
const COMPENSATORS = [
  ["amplitude_phase_control", "Amplitude-phase control", [
    ["max_gain", "max amplitude gain", "drive over target", "0.1"],
    ["max_phase_deg", "max phase shift (deg)", "drive from target", "1"],
    ["tolerance_pct", "tolerance (%)", "first-harmonic error", "0.1"],
  ]],
  ["peak_valley_control", "Peak-valley control", [
    ["max_amplitude_gain", "max amplitude correction", "fraction of the amplitude", "0.05"],
    ["max_mean_shift_n", "max mean shift (N)", "of the drive's mean", "50"],
    ["tolerance_pct", "tolerance (%)", "peaks and valleys", "0.1"],
  ]],
];
const TITLE = Object.fromEntries(COMPENSATORS.map(([key, label]) => [key, label]));
const READOUT_WINDOW_S = 1;  // the drive's amplitude over the target's, over the last second,
const MIN_TARGET_SPAN_N = 10;  // while the target moves (peak to peak) at least this much

const fieldId = (key, field) => `${key}-${field}`.replaceAll("_", "-");
const switchId = (key) => fieldId(key, "enabled");

let shown = "";  // the settings last written into the fields (changed by the server, not by typing)

function buildCompensators() {
  const group = $("compensators");
  group.replaceChildren(
    el("legend", {}, "Online compensator: one at a time (switching one on switches the other off)"),
    ...COMPENSATORS.map(([key, label, limits]) => el("div", { class: "group", role: "group", "aria-label": label },
      el("label", { class: "switch" }, el("input", { type: "checkbox", role: "switch", id: switchId(key) }), ` ${label}`),
      el("span", { class: "field-error", id: `${switchId(key)}-error` }),
      ...limits.map(([field, text, hint, step]) => {
        const id = fieldId(key, field);
        return el("div", { class: "field" },
          el("label", { for: id }, text),
          el("input", { id, type: "number", step, size: 7, "data-key": key, "data-field": field, "aria-describedby": `${id}-error` }),
          el("small", {}, hint),
          el("span", { class: "field-error", id: `${id}-error` }));
      }))),
    el("div", { class: "group" },
      el("button", { type: "button", id: "compensator-apply" }, "Apply limits"),
      el("output", { id: "compensator-state", "aria-label": "Compensator state" }, "off")),
  );
}

// What the fields say: both sections, each with its switch and limits (an empty field is sent as
// null, so that the server names it).
function fromFields() {
  return Object.fromEntries(COMPENSATORS.map(([key, , limits]) => [key, {
    enabled: $(switchId(key)).checked,
    ...Object.fromEntries(limits.map(([field]) => {
      const value = $(fieldId(key, field)).value;
      return [field, value === "" ? null : Number(value)];
    })),
  }]));
}

function clearErrors() {
  for (const node of $("compensators").querySelectorAll(".field-error")) node.textContent = "";
  for (const node of $("compensators").querySelectorAll("[aria-invalid]")) node.removeAttribute("aria-invalid");
}

// A 422's problems beside the fields they name (a whole section's beside its switch); true if all were placed.
function showFieldErrors(error) {
  if (!(error instanceof ApiError) || error.status !== 422 || !Array.isArray(error.raw)) return false;
  let placed = true;
  for (const problem of error.raw) {
    const [, key, field] = (problem.loc || []).filter((part) => part !== "body");  // controller, section, field
    const id = key && field ? fieldId(key, field) : key ? switchId(key) : null;
    const target = id && $(`${id}-error`);
    if (!target) { placed = false; continue; }
    target.textContent = problem.msg.replace(/^[\w.]+: /, "");  // the field is named by where it shows
    $(id).setAttribute("aria-invalid", "true");
  }
  return placed;
}

async function apply(action, settings) {
  clearErrors();
  say(`${action}…`);
  try {
    await put("/bench/controller", { controller: settings });
    say(`${action}: done`);
    return true;
  } catch (error) {
    if (!showFieldErrors(error)) refusal(action, error);
    else say(`${action}: refused (422): see the fields marked`, "error");
    return false;
  }
}

export function wireCompensators() {
  buildCompensators();
  for (const [key, label] of COMPENSATORS) {
    $(switchId(key)).onchange = async (event) => {
      const enabled = event.target.checked;
      const settings = fromFields();
      const others = COMPENSATORS.map(([other]) => other).filter((other) => other !== key && settings[other].enabled);
      if (enabled) for (const other of others) { settings[other].enabled = false; $(switchId(other)).checked = false; }
      const action = `${label} ${enabled ? "on" : "off"}` + (enabled && others.length ? ` (${others.map((o) => TITLE[o]).join(", ")} switched off: they are exclusive)` : "");
      if (!(await apply(action, settings))) shown = "";  // the frames put back what is in force
    };
  }
  $("compensator-apply").onclick = () => apply("Compensator limits", fromFields());
}

// The compensators' sections of the settings in force (what a run started from the console keeps).
export function compensatorSettings(controller) {
  if (!controller) return {};
  return Object.fromEntries(COMPENSATORS.map(([key]) => [key, controller[key]]).filter(([, section]) => section));
}

// The settings in force, from a frame: written into the switches and fields when they changed.
export function showCompensators(controller, live) {
  if (!controller) return;
  const settings = compensatorSettings(controller);
  const text = JSON.stringify(settings);
  if (text !== shown) {
    shown = text;
    for (const [key, , limits] of COMPENSATORS) {
      const section = settings[key] || {};
      $(switchId(key)).checked = !!section.enabled;
      for (const [field] of limits) if (field in section) $(fieldId(key, field)).value = String(section[field]);
    }
  }
  const on = COMPENSATORS.find(([key]) => settings[key] && settings[key].enabled);
  const target = on && live ? live.span("force_ref_n", READOUT_WINDOW_S) : NaN;  // N peak to peak
  const ratio = target > MIN_TARGET_SPAN_N ? live.span("drive_n", READOUT_WINDOW_S) / target : NaN;
  $("compensator-state").textContent = !on ? "off"
    : `${on[1]} on` + (Number.isFinite(ratio) ? ` · drive/target amplitude ${ratio.toFixed(3)} (last ${READOUT_WINDOW_S} s)` : "");
}

// Whether a compensator is switched on in these settings.
export const compensating = (controller) => !!controller && COMPENSATORS.some(([key]) => controller[key] && controller[key].enabled);
