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
// mission starts with. Returns the inputs by name.
export function promptFields(container, words) {
  const inputs = {};
  const scale = words.ratings;
  for (const rating of scale.items) {
    inputs[rating.name] = slider(container, `rating-${rating.name}`, rating.field_label,
      scale.low, scale.high, 1, scale.default, (v) => v);
  }
  for (const b of words.behaviours) {
    const unit = b.unit === "code" ? "" : b.unit;
    inputs[b.name] = slider(container, `pref-${b.name}`, b.field_label, b.low, b.high,
      b.step, b.default, (v) => (unit ? `${v} ${unit}` : v));
  }
  return inputs;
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
