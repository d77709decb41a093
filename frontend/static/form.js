// Form pieces shared by the practice question and the dashboard: the prompt's fields,
// built from the console's vocabulary (GET /api/vocabulary), and field errors that
// assistive technology reads with their field.

function slider(container, id, label, min, max, step, value, describe) {
  const lab = document.createElement("label");
  lab.htmlFor = id;
  lab.textContent = label;
  const input = document.createElement("input");
  Object.assign(input, { type: "range", id, name: id, min, max, step, value, required: true });
  const out = document.createElement("output");
  out.htmlFor = id;
  const show = () => { out.textContent = describe(input.value); };
  input.addEventListener("input", show);
  show();
  container.append(lab, input, out);
  return input;
}

// The prompt's sliders in `container`: the ratings, then the behaviours at the values a
// mission starts with (or `start`, a behaviour keyed by name). With `pictures`, the
// formation is picked from labelled pictures of its prototypes (formationPicker) instead
// of a 0-1 slider. Returns the inputs by name (the formation's picker has a `.value`).
export function promptFields(container, words, { start = null, pictures = false,
  prefix = "" } = {}) {
  const inputs = {};
  const scale = words.ratings;
  for (const rating of scale.items) {
    inputs[rating.name] = slider(container, `${prefix}rating-${rating.name}`,
      rating.field_label, scale.low, scale.high, 1, scale.default, (v) => v);
  }
  for (const b of words.behaviours) {
    const value = start && start[b.name] !== undefined ? onStep(start[b.name], b) : b.default;
    if (pictures && b.name === "formation") {
      inputs[b.name] = formationPicker(container, words.formations, value, prefix);
      continue;
    }
    const unit = b.unit === "code" ? "" : b.unit;
    inputs[b.name] = slider(container, `${prefix}pref-${b.name}`, b.field_label, b.low,
      b.high, b.step, value, (v) => (unit ? `${v} ${unit}` : v));
  }
  return inputs;
}

// `value` clipped to the behaviour's range and put on its slider's step.
function onStep(value, b) {
  const clipped = Math.min(b.high, Math.max(b.low, Number(value)));
  return Math.min(b.high, b.low + Math.round((clipped - b.low) / b.step) * b.step);
}

const SVG = "http://www.w3.org/2000/svg";

// A small picture of five drones in a formation prototype (`points`: the vocabulary's
// unit-spaced offsets, x ahead, y left), the direction of flight pointing up.
function formationSvg(points) {
  const svg = document.createElementNS(SVG, "svg");
  svg.setAttribute("viewBox", "-3 -3 6 6");
  svg.setAttribute("aria-hidden", "true");
  const arrow = document.createElementNS(SVG, "path");
  arrow.setAttribute("d", "M2.6 -1.6 L2.6 -2.8 M2.2 -2.3 L2.6 -2.8 L3 -2.3");
  arrow.setAttribute("class", "heading");
  svg.append(arrow);
  for (const [x, y] of points) {
    const dot = document.createElementNS(SVG, "circle");
    Object.entries({ cx: -y, cy: -x, r: 0.38 }).forEach(([k, v]) => dot.setAttribute(k, v));
    svg.append(dot);
  }
  return svg;
}

// The formation as labelled pictures, one radio button each (arrow keys move between
// them), holding the prototype's code; the one nearest to `value` is chosen. Returns
// the group (a fieldset) with `.value` (the chosen code) and `.prototype` (its name).
export function formationPicker(container, formations, value, prefix = "") {
  const group = document.createElement("fieldset");
  group.className = "formations";
  const legend = document.createElement("legend");
  legend.textContent = "Formation";
  group.append(legend);
  const nearest = formations.reduce((a, b) => (Math.abs(b.code - value) < Math.abs(a.code
    - value) ? b : a));
  for (const f of formations) {
    const label = document.createElement("label");
    const input = document.createElement("input");
    Object.assign(input, { type: "radio", name: `${prefix}formation`, value: f.name,
      id: `${prefix}formation-${f.name}`, checked: f === nearest });
    input.dataset.code = String(f.code);
    const name = document.createElement("span");
    name.textContent = f.label;
    label.append(input, formationSvg(f.picture), name);
    group.append(label);
  }
  Object.defineProperty(group, "value", {
    get: () => Number(group.querySelector("input:checked").dataset.code),
  });
  Object.defineProperty(group, "prototype", {
    get: () => group.querySelector("input:checked").value,
  });
  container.append(group);
  return group;
}

// Shows `message` in `error` and links it to `field` (aria-describedby), marking an
// input as invalid while there is a message; an empty message clears both.
export function setFieldError(field, error, message) {
  error.textContent = message;
  if (!field) return;
  if (!error.id) error.id = `${field.id}-error`;
  const described = new Set((field.getAttribute("aria-describedby") || "").split(/\s+/));
  described.delete("");
  described.add(error.id);
  field.setAttribute("aria-describedby", [...described].join(" "));
  if (!["INPUT", "SELECT", "TEXTAREA"].includes(field.tagName)) return;
  if (message) field.setAttribute("aria-invalid", "true");
  else field.removeAttribute("aria-invalid");
}

// Gives a number input the bounds the server accepts (`bounds`: an entry of the
// vocabulary's study_form or pilot_form). An exclusive minimum ("greater than 0"), which
// HTML cannot say, is checked on every input.
export function applyBounds(input, bounds) {
  if (bounds.type === "string") {
    if (bounds.max_length !== null) input.maxLength = bounds.max_length;
    return;
  }
  input.step = bounds.type === "integer" ? "1" : "any";
  if (bounds.minimum !== null) input.min = String(bounds.minimum);
  if (bounds.maximum !== null) input.max = String(bounds.maximum);
  if (bounds.exclusive_minimum) {
    const check = () => {
      const above = input.value === "" || Number(input.value) > bounds.minimum;
      input.setCustomValidity(above ? "" : `Enter a number greater than ${bounds.minimum}.`);
    };
    input.addEventListener("input", check);
    input.checkExclusive = check;
  }
}

// Whether `input` holds a value its bounds accept (see applyBounds).
export function withinBounds(input) {
  if (input.checkExclusive) input.checkExclusive();
  return input.checkValidity();
}
