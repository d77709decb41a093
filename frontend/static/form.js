// Shared by the practice question and the dashboard: the prompt's fields and error text.

export const RATINGS = [
  ["quality", "Task quality"],
  ["progress", "Task progress"],
  ["safety", "Robot safety"],
];

// name, label, unit, min, max, step, current (what the swarm starts with)
export const BEHAVIOURS = [
  ["inner", "Spacing between drones", "m", 2, 25, 0.5, 8],
  ["height", "Flying height", "m", 5, 80, 1, 20],
  ["speed", "Speed limit", "m/s", 0.5, 12, 0.1, 4],
  ["safety", "Distance to obstacles", "m", 1, 15, 0.5, 5],
  ["formation", "Formation (0 column … 1 line abreast)", "", 0, 1, 0.05, 0.5],
];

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

export function promptFields(container) {
  const inputs = {};
  for (const [key, label] of RATINGS) {
    inputs[key] = slider(container, `rating-${key}`, `${label} (1 very poor … 7 excellent)`,
      1, 7, 1, 4, (v) => v);
  }
  for (const [key, label, unit, min, max, step, value] of BEHAVIOURS) {
    inputs[key] = slider(container, `pref-${key}`, unit ? `${label} (${unit})` : label,
      min, max, step, value, (v) => (unit ? `${v} ${unit}` : v));
  }
  return inputs;
}

// A readable sentence from an error response: the fields a 422 names, else its detail.
export async function problemText(response) {
  let body = null;
  try { body = await response.json(); } catch { /* not JSON */ }
  if (response.status === 422 && body && Array.isArray(body.errors)) {
    return "Please check: " + body.errors.map((e) => `${e.field} (${e.message})`).join("; ");
  }
  if (body && typeof body.detail === "string") return body.detail;
  if (response.status >= 500) return "The console hit an internal error. Please try again.";
  return `The request failed (${response.status}).`;
}
