// The profile editor: a user profile's fields and segments, a live preview sampled by the
// server (POST /profiles/sample), CSV tables, and saving as a new profile or a new version.
import { ApiError, post, put } from "./api.js";
import { TRACE_TYPE, baseLayout } from "./live.js";
import { $, say, refusal, el, PLOT_CONFIG } from "./ui.js";

const PREVIEW_DELAY_MS = 300;

// Each segment type's fields (schema.py): [name, label, kind, required]; kinds: level (channel
// unit), number (its unit in the label), sweep, components, points.
const SEGMENT_FIELDS = {
  hold: [["duration_s", "duration (s)", "number", true], ["value", "level", "level", false]],
  ramp: [["duration_s", "duration (s)", "number", true], ["to", "end level", "level", true], ["start", "start level", "level", false]],
  step: [["duration_s", "duration (s)", "number", true], ["value", "level", "level", true]],
  sine: [["duration_s", "duration (s)", "number", true], ["amplitude", "amplitude", "level", true], ["freq_hz", "frequency (Hz)", "number", true], ["phase_deg", "phase (deg)", "number", false], ["offset", "offset", "level", false]],
  chirp: [["duration_s", "duration (s)", "number", true], ["amplitude", "amplitude", "level", true], ["start_hz", "start frequency (Hz)", "number", true], ["end_hz", "end frequency (Hz)", "number", true], ["sweep", "sweep", "sweep", true], ["offset", "offset", "level", false]],
  multisine: [["duration_s", "duration (s)", "number", true], ["offset", "offset", "level", false], ["components", "components", "components", true]],
  random: [["duration_s", "duration (s)", "number", true], ["rms", "rms level", "level", true], ["low_hz", "lowest frequency (Hz)", "number", true], ["high_hz", "highest frequency (Hz)", "number", true], ["seed", "seed", "number", true], ["offset", "offset", "level", false]],
  table: [["duration_s", "duration (s)", "number", false], ["points", "points", "points", true]],
};
const OPTIONAL_HINT = { value: "empty: the previous end value", start: "empty: the previous end value", offset: "empty: the previous end value", phase_deg: "empty: 0", duration_s: "empty: the last point's time" };
const NEW_SEGMENT = {
  hold: { type: "hold", duration_s: 1, value: 0 },
  ramp: { type: "ramp", duration_s: 1, to: 1000 },
  step: { type: "step", duration_s: 1, value: 1000 },
  sine: { type: "sine", duration_s: 2, amplitude: 1000, freq_hz: 1 },
  chirp: { type: "chirp", duration_s: 10, amplitude: 1000, start_hz: 0.5, end_hz: 10, sweep: "linear" },
  multisine: { type: "multisine", duration_s: 5, components: [{ amplitude: 500, freq_hz: 1 }, { amplitude: 300, freq_hz: 3 }] },
  random: { type: "random", duration_s: 10, rms: 300, low_hz: 0.5, high_hz: 10, seed: 1 },
  table: { type: "table", points: [[0, 0], [1, 1000]] },
};
const CHANNELS = { reference: "Reference", test_article: "Test-article" };
const LOAD_MODELS = { "": "none", spring_damper_mass: "spring-damper-mass", hinge_table: "hinge table", fmu: "FMU (co-simulation)" };
const NEW_LOAD = {
  spring_damper_mass: { model: "spring_damper_mass", stiffness_n_per_mm: 300, max_force_n: 5000 },
  hinge_table: { model: "hinge_table", position_mm: [-5, 0, 5], force_n: [[-1500, 0, 1500]], max_force_n: 5000 },
  fmu: { model: "fmu", path: "hil/spring-damper.fmu", inputs: { position_mm: "x_mm" }, outputs: { force_n: "F_n" }, max_force_n: 5000 },
};
// An FMU's variable names (text): [path under virtual_load, label, required].
const FMU_FIELDS = [
  [["path"], "FMU file (absolute, or in the profile library)", true], [["outputs", "force_n"], "force output (N)", true],
  [["inputs", "position_mm"], "position input (mm)", true], [["inputs", "velocity_mm_s"], "velocity input (mm/s)", false],
  [["inputs", "acceleration_mm_s2"], "acceleration input (mm/s²)", false], [["inputs", "time_s"], "time input (s)", false],
  [["sha256"], "SHA-256 the file must have (optional; a run pins it)", false],
];
// Each load model's number fields (virtual_load.py): [name, label with its unit].
const LOAD_FIELDS = {
  spring_damper_mass: [["stiffness_n_per_mm", "stiffness k (N/mm)"], ["damping_n_s_per_mm", "damping c (N·s/mm)"], ["mass_kg", "mass m (kg)"], ["preload_n", "preload (N)"], ["dead_band_mm", "dead band (mm)"], ["backlash_mm", "backlash (mm)"], ["max_force_n", "max force (N)"], ["inertia_compensation_kg", "bench inertia compensated (kg)"]],
  hinge_table: [["rate_n_s_per_mm", "rate term (N·s/mm)"], ["max_force_n", "max force (N)"], ["inertia_compensation_kg", "bench inertia compensated (kg)"]],
  fmu: [["max_force_n", "max force (N)"], ["inertia_compensation_kg", "bench inertia compensated (kg)"]],
};

// "1, 2.5, 4" (commas, semicolons, tabs or spaces) -> numbers.
export function parseRow(text) {
  const cells = text.trim().split(/\s*[,;\t ]\s*/).filter((c) => c !== "");
  const numbers = cells.map(Number);
  const bad = cells.find((c, i) => !Number.isFinite(numbers[i]));
  if (bad !== undefined) throw new Error(`"${bad.slice(0, 30)}" is not a number`);
  if (!numbers.length) throw new Error("give at least one number");
  return numbers;
}

// One row of numbers per non-empty line.
export function parseRows(text) {
  return text.split(/\r?\n/).filter((line) => line.trim()).map((line, i) => {
    try {
      return parseRow(line);
    } catch (e) {
      throw new Error(`line ${i + 1}: ${e.message}`);
    }
  });
}

// "name = value" lines (an FMU's parameters) -> { name: number }.
export function parseParameters(text) {
  const parameters = {};
  text.split(/\r?\n/).forEach((line, i) => {
    if (!line.trim()) return;
    const match = /^\s*([^=\s]+)\s*=\s*(\S+)\s*$/.exec(line);
    if (!match) throw new Error(`line ${i + 1}: write name = value`);
    const value = Number(match[2]);
    if (!Number.isFinite(value)) throw new Error(`line ${i + 1}: "${match[2].slice(0, 30)}" is not a number`);
    parameters[match[1]] = value;
  });
  return parameters;
}

// "time_s,value" lines (a header line is allowed first; commas, semicolons or tabs) -> points.
export function parseTableCsv(text) {
  const points = [];
  const lines = text.split(/\r?\n/);
  lines.forEach((line, i) => {
    const trimmed = line.trim();
    if (!trimmed) return;
    const cells = trimmed.split(/\s*[,;\t]\s*/);
    const numbers = cells.map((c) => (c === "" ? NaN : Number(c)));
    if (cells.length === 2 && numbers.every(Number.isFinite)) {
      points.push(numbers);
    } else if (!(points.length === 0 && cells.length === 2 && numbers.every(Number.isNaN))) {
      throw new Error(`line ${i + 1}: expected two numbers (time_s, value), got "${trimmed.slice(0, 60)}"`);
    }
  });
  if (points.length < 2) throw new Error(`a table needs at least two points (time_s, value); this one has ${points.length}`);
  return points;
}

const pointsText = (points) => points.map(([t, v]) => `${t},${v}`).join("\n");
const clone = (value) => JSON.parse(JSON.stringify(value));

export class ProfileEditor {
  constructor({ saved }) {
    this.saved = saved;            // called with the stored profile after a save
    this.root = $("profile-editor");
    this.draft = null;
    this.target = null;            // the stored profile a save adds a version to, or null for a new one
    this.timer = null;
    this.sequence = 0;
  }

  // --- opening -------------------------------------------------------------------------

  create() {
    this.open({ name: "", description: "", mode: "force", preload_n: 0, fade_in_s: 0, fade_out_s: 0, reference: [clone(NEW_SEGMENT.hold)], test_article: [] }, null);
  }

  edit(profile) {
    this.open(clone(profile.body), profile);
  }

  copy(profile) {
    this.open({ ...clone(profile.body), name: `${profile.name} (copy)` }, null);
  }

  open(draft, target) {
    this.draft = { description: "", mode: "force", preload_n: 0, fade_in_s: 0, fade_out_s: 0, test_article: [], ...draft };
    this.target = target;
    this.root.hidden = false;
    this.render();
    this.schedulePreview(0);
    $("editor-name").focus();
  }

  close() {
    clearTimeout(this.timer);
    this.root.hidden = true;
    this.draft = null;
  }

  // --- form ----------------------------------------------------------------------------

  unit(channel) {
    return channel === "test_article" ? "mm" : this.draft.mode === "open_loop" ? "V" : "N";
  }

  render() {
    const d = this.draft;
    const title = this.target ? `Editing “${this.target.name}” (saves version ${Math.max(...this.target.versions) + 1})` : "New profile";
    const form = el("form", { id: "editor-form", novalidate: true, onsubmit: (e) => { e.preventDefault(); this.save(); } },
      el("div", { class: "editor-grid" },
        this.input(["name"], "Name", d.name, { type: "text", required: true }),
        this.input(["description"], "Description", d.description, { type: "text" }),
        this.select(["mode"], "Mode", d.mode, [["force", "force (reference in N)"], ["open_loop", "open loop (valve command in V)"]]),
        this.input(["preload_n"], "Preload (N)", d.preload_n, { type: "number" }),
        this.input(["fade_in_s"], "Fade-in (s)", d.fade_in_s, { type: "number", min: "0" }),
        this.input(["fade_out_s"], "Fade-out (s)", d.fade_out_s, { type: "number", min: "0" })),
      this.segmentList("reference"),
      this.segmentList("test_article"),
      this.virtualLoad(),
      el("ul", { id: "editor-errors", class: "error", role: "alert", "aria-label": "Profile errors" }),
      el("div", { class: "group" },
        el("button", { type: "submit", id: "editor-save" }, "Save profile"),
        el("button", { type: "button", onclick: () => this.close() }, "Close editor")));
    const preview = this.root.querySelector("#plot-editor") || el("div", { id: "plot-editor", class: "plot", role: "img", "aria-label": "Preview of the reference and the test-article motion" });
    this.root.replaceChildren(el("h2", { id: "editor-title" }, title), preview, form);
  }

  // The virtual load (profiles/virtual_load.py): none, a spring-damper-mass, a hinge table or an FMU
  // (its file, variable names and parameters).
  virtualLoad() {
    const load = this.draft.virtual_load;
    const model = el("select", {}, ...Object.entries(LOAD_MODELS).map(([value, text]) => new Option(text, value)));
    model.value = load ? load.model : "";
    model.addEventListener("change", () => {
      if (model.value) this.draft.virtual_load = clone(NEW_LOAD[model.value]);
      else delete this.draft.virtual_load;
      this.changed();
    });
    const box = el("fieldset", { id: "editor-virtual_load", class: "segments" },
      el("legend", {}, "Virtual load (the force answers the test article's measured motion)"),
      el("span", { class: "field-error", id: "editor-virtual_load-error" }),
      el("div", { class: "editor-grid" }, this.field(["virtual_load", "model"], "model", model)));
    if (!load) return box;
    const fields = el("div", { class: "editor-grid" });
    for (const [name, text] of LOAD_FIELDS[load.model]) fields.append(this.input(["virtual_load", name], text, load[name], { required: name === "stiffness_n_per_mm" || name === "max_force_n" }));
    box.append(fields);
    if (load.model === "fmu") {
      const names = el("div", { class: "editor-grid" });
      for (const [key, text, required] of FMU_FIELDS) {
        const value = key.reduce((node, part) => (node ? node[part] : undefined), load);
        names.append(this.input(["virtual_load", ...key], text, value, { type: "text", required, unsetEmpty: !required }));
      }
      names.append(this.numbers(["virtual_load", "parameters"], "parameters (one “name = value” per line, set before the FMU initialises)",
        load.parameters || {}, 3, parseParameters, (v) => Object.entries(v).map(([name, value]) => `${name} = ${value}`).join("\n")));
      box.append(names);
    }
    if (load.model === "hinge_table") {
      box.append(el("div", { class: "editor-grid" },
        this.numbers(["virtual_load", "position_mm"], "positions (mm, comma-separated, increasing)", load.position_mm, 2, parseRow, (v) => v.join(", ")),
        this.numbers(["virtual_load", "schedule_time_s"], "schedule times (s, one per force row; empty for a single row)", load.schedule_time_s || [], 2, (t) => (t.trim() ? parseRow(t) : []), (v) => v.join(", ")),
        this.numbers(["virtual_load", "force_n"], "force rows (N: one line per schedule time, one value per position)", load.force_n, 5, parseRows, (rows) => rows.map((r) => r.join(", ")).join("\n"))));
    }
    return box;
  }

  // A text area of numbers bound to the draft at `path`: parsed on input, a parse error shown beside it.
  numbers(path, labelText, value, rows, parse, format) {
    const text = el("textarea", { rows, spellcheck: "false" });
    text.value = format(value);
    text.addEventListener("input", () => {
      try {
        this.set(path, parse(text.value));
      } catch (e) {
        this.showErrors([{ loc: ["body", ...path], msg: e.message }]);
      }
    });
    return this.field(path, labelText, text);
  }

  // A labelled field bound to the draft at `path`; its id follows the path, so the server's
  // error locations find it.
  field(path, labelText, control, hint) {
    const id = `editor-${path.join("-")}`;
    control.id = id;
    control.setAttribute("aria-describedby", `${id}-error`);
    const label = el("label", { for: id });
    if (path.length > 1) label.append(el("span", { class: "sr-only" }, this.context(path)));
    label.append(labelText);
    return el("div", { class: "field", "data-path": path.join(".") }, label, control, hint ? el("small", {}, hint) : "", el("span", { class: "field-error", id: `${id}-error` }));
  }

  // "Reference segment 2 " (the hidden start of a nested field's accessible name).
  context(path) {
    if (path[0] === "virtual_load") return "Virtual load ";
    let text = `${CHANNELS[path[0]]} segment ${path[1] + 1} `;
    if (path[2] === "components" && path.length > 3) text += `component ${path[3] + 1} `;
    return text;
  }

  input(path, labelText, value, { type = "number", required = false, min, unsetEmpty = false } = {}) {
    const control = el("input", { type, step: type === "number" ? "any" : undefined, min, required });
    control.value = value === null || value === undefined ? "" : String(value);
    control.addEventListener("input", () => {
      const raw = control.value.trim();
      this.set(path, type === "number" ? (raw === "" ? undefined : Number(raw)) : raw === "" && unsetEmpty ? undefined : control.value);
    });
    return this.field(path, labelText, control, OPTIONAL_HINT[path[path.length - 1]] && !required ? OPTIONAL_HINT[path[path.length - 1]] : "");
  }

  select(path, labelText, value, options) {
    const control = el("select", {}, ...options.map(([v, text]) => new Option(text, v)));
    control.value = value;
    control.addEventListener("change", () => {
      this.set(path, control.value);
    });
    return this.field(path, labelText, control);
  }

  set(path, value) {
    let node = this.draft;
    for (const key of path.slice(0, -1)) node = node[key];
    const key = path[path.length - 1];
    if (value === undefined) delete node[key];
    else node[key] = value;
    if (path[0] === "mode") this.render();
    this.schedulePreview();
  }

  segmentList(channel) {
    const segments = this.draft[channel];
    const name = CHANNELS[channel];
    const type = el("select", {}, ...Object.keys(SEGMENT_FIELDS).map((t) => new Option(t, t)));
    type.value = "sine";
    const list = el("fieldset", { id: `editor-${channel}`, class: "segments" },
      el("legend", {}, channel === "reference" ? `Reference segments (${this.unit(channel)})` : "Test-article motion (mm; none: held still at 0)"),
      el("span", { class: "field-error", id: `editor-${channel}-error` }),
      ...segments.map((segment, index) => this.segment(channel, segment, index)),
      el("div", { class: "group" },
        this.field([`new-${channel}-type`], `New ${name.toLowerCase()} segment type`, type),
        el("button", { type: "button", onclick: () => { segments.push(clone(NEW_SEGMENT[type.value])); this.changed(); } }, `Add ${name.toLowerCase()} segment`)));
    return list;
  }

  segment(channel, segment, index) {
    const segments = this.draft[channel];
    const path = [channel, index];
    const label = `${CHANNELS[channel]} segment ${index + 1}`;
    const move = (delta) => {
      const [moved] = segments.splice(index, 1);
      segments.splice(index + delta, 0, moved);
      this.changed();
    };
    const typeSelect = el("select", {}, ...Object.keys(SEGMENT_FIELDS).map((t) => new Option(t, t)));
    typeSelect.value = segment.type;
    typeSelect.addEventListener("change", () => {
      segments[index] = { ...clone(NEW_SEGMENT[typeSelect.value]), duration_s: segment.duration_s ?? NEW_SEGMENT[typeSelect.value].duration_s };
      this.changed();
    });
    const box = el("fieldset", { id: `editor-${path.join("-")}`, class: "segment" },
      el("legend", {}, `${index + 1}. ${segment.type}`),
      el("div", { class: "group" },
        this.field([...path, "type"], "type", typeSelect),
        el("button", { type: "button", "aria-label": `Move ${label} up`, disabled: index === 0, onclick: () => move(-1) }, "↑"),
        el("button", { type: "button", "aria-label": `Move ${label} down`, disabled: index === segments.length - 1, onclick: () => move(1) }, "↓"),
        el("button", { type: "button", "aria-label": `Remove ${label}`, onclick: () => { segments.splice(index, 1); this.changed(); } }, "Remove")),
      el("span", { class: "field-error", id: `editor-${path.join("-")}-error` }));
    const fields = el("div", { class: "editor-grid" });
    for (const [name, text, kind, required] of SEGMENT_FIELDS[segment.type]) {
      const at = [...path, name];
      if (kind === "level") fields.append(this.input(at, `${text} (${this.unit(channel)})`, segment[name], { required }));
      else if (kind === "number") fields.append(this.input(at, text, segment[name], { required, min: name === "duration_s" ? "0" : undefined }));
      else if (kind === "sweep") fields.append(this.select(at, text, segment.sweep || "linear", [["linear", "linear"], ["logarithmic", "logarithmic"]]));
      else if (kind === "components") box.append(fields, this.components(channel, segment, at));
      else if (kind === "points") box.append(fields, this.points(channel, segment, at));
    }
    if (!box.contains(fields)) box.append(fields);
    return box;
  }

  components(channel, segment, path) {
    const list = el("div", { id: `editor-${path.join("-")}`, class: "components" },
      el("span", { class: "field-error", id: `editor-${path.join("-")}-error` }));
    segment.components.forEach((component, i) => {
      const at = [...path, i];
      list.append(el("div", { class: "editor-grid" },
        this.input([...at, "amplitude"], `amplitude (${this.unit(channel)})`, component.amplitude, { required: true }),
        this.input([...at, "freq_hz"], "frequency (Hz)", component.freq_hz, { required: true }),
        this.input([...at, "phase_deg"], "phase (deg)", component.phase_deg),
        el("button", { type: "button", "aria-label": `Remove ${this.context(at).trim()}`, onclick: () => { segment.components.splice(i, 1); this.changed(); } }, "Remove component")));
    });
    list.append(el("button", { type: "button", onclick: () => { segment.components.push({ amplitude: 100, freq_hz: 5 }); this.changed(); } }, `Add component to ${CHANNELS[channel].toLowerCase()} segment ${path[1] + 1}`));
    return list;
  }

  // A table's points as "time_s,value" lines, from the text area or a CSV file.
  points(channel, segment, path) {
    const text = el("textarea", { rows: 6, spellcheck: "false" });
    text.value = pointsText(segment.points);
    const error = (message) => this.showErrors(message ? [{ loc: ["body", ...path], msg: message }] : []);
    const summary = el("small", { id: `editor-${path.join("-")}-summary` }, `${segment.points.length} points`);
    text.addEventListener("input", () => {
      try {
        segment.points = parseTableCsv(text.value);
        summary.textContent = `${segment.points.length} points`;
        error(null);
        this.schedulePreview();
      } catch (e) {
        error(e.message);
      }
    });
    const file = el("input", { type: "file", accept: ".csv,text/csv,text/plain" });
    file.addEventListener("change", async () => {
      const chosen = file.files[0];
      if (!chosen) return;
      try {
        segment.points = parseTableCsv(await chosen.text());
        text.value = pointsText(segment.points);
        summary.textContent = `${segment.points.length} points from ${chosen.name}`;
        error(null);
        this.schedulePreview(0);
      } catch (e) {
        error(`${chosen.name}: ${e.message}`);
      }
    });
    const fileField = this.field([...path, "csv"], "CSV table (time_s, value)", file);
    const pointsField = this.field(path, `points (time_s, ${this.unit(channel)})`, text);
    pointsField.append(summary);
    return el("div", { class: "editor-grid" }, pointsField, fileField);
  }

  changed() {
    this.render();
    this.schedulePreview();
  }

  // --- preview, errors, save -------------------------------------------------------------

  schedulePreview(delay = PREVIEW_DELAY_MS) {
    clearTimeout(this.timer);
    this.timer = setTimeout(() => this.preview(), delay);
  }

  async preview() {
    if (!this.draft) return;
    const sequence = ++this.sequence;
    try {
      // The name does not shape the signal: a missing one is reported on saving, not here.
      const sampled = await post("/profiles/sample", { ...this.draft, name: this.draft.name || "preview" });
      if (sequence !== this.sequence || !this.draft) return;
      this.showErrors([]);
      this.plot(sampled);
    } catch (error) {
      if (sequence !== this.sequence) return;
      if (error instanceof ApiError && error.status === 422) this.showErrors(error.raw);
      else refusal("Preview", error);
    }
  }

  plot(sampled) {
    const data = [
      { type: TRACE_TYPE, mode: "lines", name: `reference (${sampled.reference_unit})`, x: sampled.time_s, y: sampled.reference, line: { width: 1.5 } },
      { type: TRACE_TYPE, mode: "lines", name: "test-article set-point (mm)", x: sampled.time_s, y: sampled.test_position_mm, yaxis: "y2", line: { width: 1.5 } },
    ];
    const layout = baseLayout(`Preview: ${sampled.duration_s} s, ${sampled.samples} samples at the control period`, "time (s)", `reference (${sampled.reference_unit})`);
    layout.yaxis2 = { title: { text: "position (mm)" }, overlaying: "y", side: "right" };
    layout.margin.r = 60;
    layout.uirevision = undefined;
    Plotly.react($("plot-editor"), data, layout, PLOT_CONFIG);
  }

  // The server's field errors next to their fields (the nearest enclosing one), listed below.
  showErrors(detail) {
    for (const node of this.root.querySelectorAll(".field-error")) node.textContent = "";
    for (const node of this.root.querySelectorAll("[aria-invalid]")) node.removeAttribute("aria-invalid");
    const list = $("editor-errors");
    list.replaceChildren();
    for (const error of detail || []) {
      const loc = (error.loc || []).filter((part, i) => !(i === 0 && part === "body"));
      for (let n = loc.length; n >= 0; n--) {
        const target = $(`editor-${loc.slice(0, n).join("-")}-error`);
        if (!target) continue;
        target.textContent = [target.textContent, error.msg].filter(Boolean).join("; ");
        $(`editor-${loc.slice(0, n).join("-")}`)?.setAttribute("aria-invalid", "true");
        break;
      }
      const where = loc.map((part) => (typeof part === "number" ? `#${part + 1}` : part)).join(" ");
      list.append(el("li", {}, where ? `${where}: ${error.msg}` : error.msg));
    }
  }

  async save() {
    const action = this.target ? "Save version" : "Save profile";
    try {
      const stored = this.target ? await put(`/profiles/${this.target.id}`, this.draft) : await post("/profiles", this.draft);
      this.showErrors([]);
      this.close();
      await this.saved(stored);
      say(`${action}: saved “${stored.name}” version ${stored.version}`);
    } catch (error) {
      if (error instanceof ApiError && error.status === 422) {
        this.showErrors(error.raw);
        say(`${action}: the profile has errors (listed under the form)`, "error");
      } else {
        refusal(action, error);
      }
    }
  }
}
