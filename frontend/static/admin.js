// The experimenter's dashboard: log in with the admin token, then studies, live
// sessions, pilots, learning, export and withdrawal over the console's REST API.
import uPlot from "/vendor/uplot/uPlot.esm.js";
import { client, problemText, repeat, vocabulary } from "/static/api.js";
import { applyBounds, setFieldError, withinBounds } from "/static/form.js";
import { renderHead, renderRows } from "/static/table.js";
import { showSpread, showTimeline } from "/static/timeline.js";

// The study form's number fields (their bounds and defaults come from the vocabulary).
const NUMBERS = ["site_seed", "num_drones", "query_threshold", "query_budget",
  "query_interval_s", "query_timeout_s", "first_query_after_s", "answer_hold_min_s",
  "query_gap_after_answer_s", "mission_duration_s", "speed"];
const TEXTS = ["name", "consent_text", "prolific_return_url"];
const PILOT = ["sessions", "speed", "max_queries"];
const REFRESH_MS = 2000;
const $ = (id) => document.getElementById(id);
let token = sessionStorage.getItem("plba-admin") || "";
let words = null;
let studies = [];
let current = null;
let editing = null;
let chart = null;
let polling = null;
let ticks = 0;

const api = client({
  token: () => token,
  onUnauthorized: () => logout("Your admin token was not accepted; please log in again."),
});

function logout(message = "") {
  token = "";
  sessionStorage.removeItem("plba-admin");
  if (polling) polling.stop();
  polling = null;
  $("app").hidden = true;
  $("login").hidden = false;
  setFieldError($("token"), $("login-error"), message);
}

$("login-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  await ready;
  const input = $("token");
  const value = input.value.trim();
  if (!value) {
    setFieldError(input, $("login-error"), "Please enter the admin token.");
    return;
  }
  const response = await client({ token: () => value }).get("/api/studies");
  if (!response.ok) {
    setFieldError(input, $("login-error"), response.status === 401 ? "That token is not right."
      : await problemText(response));
    return;
  }
  token = value;
  sessionStorage.setItem("plba-admin", token);
  await enter();
});
$("logout").addEventListener("click", () => logout());

async function enter() {
  setFieldError($("token"), $("login-error"), "");
  $("login").hidden = true;
  $("app").hidden = false;
  await loadStudies();
  if (polling) polling.stop();
  // After each refresh has finished, never on a clock: a slow console gets no pile-up.
  polling = repeat(() => refresh(), REFRESH_MS);
}

async function loadStudies(select = null) {
  const response = await api.get("/api/studies");
  studies = await response.json();
  const menu = $("study-select");
  menu.replaceChildren(...studies.map((s) => new Option(s.name, s.id)));
  if (!studies.length) {
    openEditor(null);
    return;
  }
  const wanted = select || (current && current.id) || studies[studies.length - 1].id;
  menu.value = wanted;
  await choose(wanted);
}

async function choose(studyId) {
  current = studies.find((s) => s.id === studyId) || null;
  $("study-view").hidden = current === null;
  stopWatching();
  if (chart) chart.destroy();
  chart = null;
  $("sessions").tBodies[0].replaceChildren();
  await refresh({ full: true });
}
$("study-select").addEventListener("change", (e) => choose(e.target.value));

// --- forms and tables from the vocabulary ------------------------------------------

// The element an error of `field` (a 422's name: "name", "config.speed") belongs to.
function fieldFor(field) {
  return $(`f-${field.split(".").pop()}`);
}

function decimals(step) {
  return (String(step).split(".")[1] || "").length;
}

function fmt(value, digits = 1) {
  return Number(value).toFixed(digits);
}

const labelOf = (s) => s.participant_label || s.participant_id;

function progressCell(s) {
  const bar = document.createElement("progress");
  bar.max = 1;
  bar.value = s.progress;
  bar.setAttribute("aria-label", `Progress of ${labelOf(s)}`);
  const text = document.createElement("span");
  text.textContent = ` ${Math.round(s.progress * 100)} %`;
  const cell = document.createDocumentFragment();
  cell.append(bar, text);
  return cell;
}

// How many failures were recorded for the session, and the latest causes (newest first).
function failuresCell(s) {
  if (!s.failures) return document.createTextNode("–");
  const details = document.createElement("details");
  const summary = document.createElement("summary");
  summary.textContent = `${s.failures} ${s.failures === 1 ? "failure" : "failures"}`;
  const list = document.createElement("ul");
  for (const f of s.latest_failures) {
    const item = document.createElement("li");
    const when = new Date(f.at).toLocaleTimeString();
    item.textContent = `${when} ${f.kind.replaceAll("_", " ")}: ${f.error}: ${f.message}`;
    list.append(item);
  }
  details.append(summary, list);
  return details;
}

// The row's buttons, named with the participant ("Withdraw P-12") so that a list of the
// page's buttons says whose they are. They act on the row's latest data.
function actionsCell(s) {
  const button = (text, className, action) => {
    const b = document.createElement("button");
    b.type = "button";
    b.className = className;
    b.textContent = text;
    b.setAttribute("aria-label", `${text} ${labelOf(s)}`);
    b.addEventListener("click", (event) => action(event.currentTarget.closest("tr")));
    return b;
  };
  const watch = button("Watch", "secondary", (row) => startWatching(row.item));
  watch.dataset.action = "watch";
  const plots = button("Timeline", "secondary", (row) => openTimeline(row.item));
  const cell = document.createDocumentFragment();
  cell.append(watch, " ", plots, " ", button("Withdraw", "danger", withdrawParticipant));
  return cell;
}

// Only a mission that can fly can be watched.
function updateActions(td, s) {
  td.querySelector("[data-action=watch]").disabled = !["created", "running"].includes(s.state);
}

const SESSION_COLUMNS = [
  { head: "Participant", text: labelOf },
  { head: "Condition", text: (s) => (s.pilot ? `${s.condition} (pilot)` : s.condition) },
  { head: "State", text: (s) => s.state.replaceAll("_", " ") },
  { head: "Progress", key: (s) => `${labelOf(s)} ${s.progress}`, render: progressCell },
  { head: "Scene", text: (s) => (s.scene || "–").replaceAll("_", " ") },
  { head: "Answered", text: (s) => s.answered },
  { head: "Expired", text: (s) => `${s.expired}${s.pending ? " (1 open)" : ""}` },
  { head: "Failures", render: failuresCell,
    key: (s) => `${s.failures} ${s.latest_failures.map((f) => f.at).join(" ")}` },
  { head: "Actions", key: labelOf, render: actionsCell, update: updateActions },
];

const VERSION_COLUMNS = [
  { head: "Version", text: (v) => v.version, className: "num" },
  { head: "Kind", text: (v) => v.kind },
  { head: "Answers", text: (v) => v.num_data, className: "num" },
  { head: "Error before", className: "num", text: (v) =>
    (v.metrics.error_before === undefined ? "–" : fmt(v.metrics.error_before, 4)) },
  { head: "Metrics", text: (v) => Object.entries(v.metrics)
    .filter(([k]) => k !== "error_before" && k !== "num_data")
    .map(([k, m]) => `${k} ${typeof m === "number" ? fmt(m, 4) : m}`).join(", ") || "–" },
  { head: "Created", text: (v) => v.created_at.replace("T", " ").slice(0, 19) },
];

// Scene, n, and each behaviour's mean ± sd, to the places of its slider's step.
function preferenceColumns() {
  return [
    { head: "Scene", text: (p) => p.scene.replaceAll("_", " ") },
    { head: "n", text: (p) => p.n, className: "num" },
    ...words.behaviours.map((b) => {
      const digits = Math.max(1, decimals(b.step));
      return { head: b.field_label, className: "num", text: (p) =>
        `${fmt(p.mean[b.name], digits)} ± ${fmt(Math.sqrt(p.var[b.name]), digits)}` };
    }),
  ];
}

function buildForms() {
  for (const name of [...NUMBERS, ...TEXTS]) applyBounds($(`f-${name}`), words.study_form[name]);
  for (const name of PILOT) {
    applyBounds($(`p-${name}`), words.pilot_form[name]);
    $(`p-${name}`).value = words.pilot_form[name].default;
  }
  for (const scene of words.scene_types) {
    const label = document.createElement("label");
    label.className = "inline";
    const box = document.createElement("input");
    Object.assign(box, { type: "checkbox", name: "scene_types", value: scene.name });
    label.append(box, ` ${scene.label}`);
    $("scene-boxes").append(label);
  }
  clearErrors();
  renderHead($("sessions"), SESSION_COLUMNS);
  renderHead($("preferences"), preferenceColumns());
  renderHead($("versions"), VERSION_COLUMNS);
}

// --- the study form ----------------------------------------------------------------

function openEditor(study) {
  editing = study;
  $("editor-title").textContent = study ? `Edit “${study.name}”` : "New study";
  const form = $("study-form");
  form.reset();
  clearErrors();
  const config = study ? study.config : null;
  const defaults = words.study_form;
  $("f-name").value = study ? study.name : "";
  for (const name of NUMBERS) {
    $(`f-${name}`).value = (config ? config[name] : defaults[name].default) ?? "";
  }
  $("f-yoked").checked = Boolean(config && config.yoked);
  $("f-consent_text").value = config ? config.consent_text : defaults.consent_text.default;
  $("f-prolific_return_url").value = (config && config.prolific_return_url) || "";
  for (const box of form.querySelectorAll("[name=conditions]")) {
    box.checked = config ? config.conditions.includes(box.value) : box.value === "plba";
  }
  for (const box of form.querySelectorAll("[name=scene_types]")) {
    box.checked = Boolean(config && config.scene_types && config.scene_types.includes(box.value));
  }
  $("study-editor").hidden = false;
  $("f-name").focus();
}
$("new-study").addEventListener("click", () => openEditor(null));
$("edit-study").addEventListener("click", () => openEditor(current));
$("cancel-study").addEventListener("click", () => { $("study-editor").hidden = true; });

function clearErrors() {
  for (const span of document.querySelectorAll("#study-form [data-field]")) {
    setFieldError(fieldFor(span.dataset.field), span, "");
  }
  $("form-error").textContent = "";
}

function fieldError(field, message) {
  const span = document.querySelector(`#study-form [data-field="${field}"]`);
  if (span) setFieldError(fieldFor(field), span, message);
  return Boolean(span);
}

// The number in `input`, whole for an integer field.
function numberIn(input, bounds) {
  return bounds.type === "integer" ? parseInt(input.value, 10) : parseFloat(input.value);
}

function readForm() {
  const form = $("study-form");
  let ok = true;
  const fail = (field, input, message) => {
    fieldError(field, message);
    if (ok && input) input.focus();
    ok = false;
  };
  const name = $("f-name");
  if (!name.value.trim()) fail("name", name, "Give the study a name.");
  const config = {};
  for (const key of NUMBERS) {
    const input = $(`f-${key}`);
    const bounds = words.study_form[key];
    if (bounds.default === null && input.value === "") continue;  // the server's default
    if (!withinBounds(input) || input.value === "") {
      fail(`config.${key}`, input, input.validationMessage || "Enter a number.");
    } else {
      config[key] = numberIn(input, bounds);
    }
  }
  config.conditions = [...form.querySelectorAll("[name=conditions]:checked")].map((b) => b.value);
  config.yoked = $("f-yoked").checked;
  if (!config.conditions.length) fail("config.conditions", null, "Tick at least one condition.");
  const scenes = [...form.querySelectorAll("[name=scene_types]:checked")].map((b) => b.value);
  config.scene_types = scenes.length ? scenes : null;
  config.consent_text = $("f-consent_text").value;
  if (!config.consent_text.trim()) fail("config.consent_text", $("f-consent_text"),
    "Participants must read something before they consent.");
  const url = $("f-prolific_return_url");
  if (!url.checkValidity()) fail("config.prolific_return_url", url, "Enter a full URL.");
  config.prolific_return_url = url.value.trim() || null;
  return ok ? { name: name.value.trim(), config } : null;
}

$("study-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  clearErrors();
  const body = readForm();
  if (body === null) return;
  const response = editing
    ? await api.put(`/api/admin/studies/${editing.id}`, body)
    : await api.post("/api/studies", body);
  if (!response.ok) {
    const text = await problemText(response.clone());
    const detail = await response.json().catch(() => ({}));
    const named = (detail.errors || []).filter((e) => fieldError(e.field, e.message));
    $("form-error").textContent = named.length ? "Please correct the marked fields." : text;
    return;
  }
  const study = await response.json();
  $("study-editor").hidden = true;
  await loadStudies(study.id);
});

// --- overview, sessions, watching ----------------------------------------------------

function startWatching(s) {
  $("watch").hidden = false;
  $("watch-title").textContent = `Watching ${labelOf(s)}`;
  // Watch links carry their issue time, so each refresh brings a new one: reload the
  // view only for another session.
  const view = $("watch-view");
  if (view.dataset.session !== s.session_id || !view.getAttribute("src")) {
    view.dataset.session = s.session_id;
    view.src = s.watch_url;
  }
  $("watch").scrollIntoView();
}

function stopWatching() {
  $("watch").hidden = true;
  $("watch-view").removeAttribute("src");
  delete $("watch-view").dataset.session;
}
$("stop-watch").addEventListener("click", stopWatching);

async function openTimeline(s) {
  $("timeline").hidden = false;
  $("timeline-title").textContent = `Timeline of ${labelOf(s)} (${s.condition})`;
  await showTimeline(api, $("timeline-plots"), s.session_id, words.behaviours);
  $("timeline").scrollIntoView();
}
$("close-timeline").addEventListener("click", () => { $("timeline").hidden = true; });

async function withdrawParticipant(row) {
  const s = row.item;
  const label = labelOf(s);
  if (!window.confirm(`Withdraw ${label}? Every row of their sessions is deleted.`)) return;
  const response = await api.post(`/api/admin/participants/${s.participant_id}/withdraw`);
  if (!response.ok) {
    $("app-error").textContent = await problemText(response);
    return;
  }
  const done = await response.json();
  const rows = Object.values(done.deleted).reduce((a, b) => a + b, 0);
  $("app-error").textContent = "";
  $("export-status").textContent = `${label} withdrawn: ${rows} rows deleted.`;
  if ($("watch-view").dataset.session === s.session_id) stopWatching();
  row.remove();
}

let refreshing = Promise.resolve();

// One refresh at a time: a call waits for the one running (the poll, a study chosen,
// a pilot started may all ask at once).
function refresh(options = {}) {
  refreshing = refreshing.then(() => refreshNow(options));
  return refreshing;
}

async function refreshNow({ full = false } = {}) {
  const study = current;
  if (!study) return;
  try {
    const response = await api.get(`/api/admin/studies/${study.id}/overview`);
    if (!response.ok) throw new Error(await problemText(response));
    const o = await response.json();
    if (study !== current) return;  // another study was chosen meanwhile
    $("study-title").textContent = o.name;
    $("join-url").textContent = o.join_url;
    $("join-url").href = o.join_url;
    $("counts").textContent = `${o.consented} consented · ${o.declined} declined · `
      + `${o.withdrawn} withdrawn · conditions: ${o.config.conditions.join(", ")}`;
    renderRows($("sessions"), SESSION_COLUMNS, o.sessions, (s) => s.session_id);
    $("no-sessions").hidden = o.sessions.length > 0;
    await refreshPilots(study);
    ticks += 1;
    if (full || ticks % 3 === 0) await refreshLearning(study);
    $("app-error").textContent = "";
  } catch (error) {
    if (token) $("app-error").textContent = `Could not refresh: ${error.message}`;
  }
}

// --- export, pilots, learning --------------------------------------------------------

async function exportAs(format) {
  $("export-status").textContent = "Preparing the export …";
  const response = await api.get(`/api/studies/${current.id}/export?format=${format}`);
  if (!response.ok) {
    $("export-status").textContent = await problemText(response);
    return;
  }
  const url = URL.createObjectURL(await response.blob());
  const link = document.createElement("a");
  link.href = url;
  link.download = `${current.id}-${format}.zip`;
  document.body.append(link);
  link.click();
  link.remove();
  setTimeout(() => URL.revokeObjectURL(url), 60_000);
  $("export-status").textContent = `Exported ${format.toUpperCase()} with the codebook.`;
}
$("export-csv").addEventListener("click", () => exportAs("csv"));
$("export-jsonl").addEventListener("click", () => exportAs("jsonl"));

$("pilot-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  const error = $("pilot-error");
  const inputs = PILOT.map((name) => $(`p-${name}`));
  for (const input of inputs) setFieldError(input, error, "");
  const bad = inputs.find((i) => !withinBounds(i) || i.value === "");
  if (bad) {
    setFieldError(bad, error,
      `${bad.labels[0].textContent}: ${bad.validationMessage || "Enter a number."}`);
    bad.focus();
    return;
  }
  const body = Object.fromEntries(PILOT.map((name, i) =>
    [name, numberIn(inputs[i], words.pilot_form[name])]));
  const response = await api.post(`/api/admin/studies/${current.id}/pilot`, body);
  error.textContent = response.ok ? "" : await problemText(response);
  await refresh();
});

async function refreshPilots(study) {
  const response = await api.get(`/api/admin/studies/${study.id}/pilots`);
  if (!response.ok) return;
  const pilots = await response.json();
  $("pilots").replaceChildren(...pilots.map((p) => {
    const item = document.createElement("li");
    item.textContent = `${p.pilot_id}: ${p.sessions} bots, ${p.running} running, `
      + `${p.answered} answered, ${p.expired} expired`
      + (p.errors.length ? `, errors: ${p.errors.join("; ")}` : "");
    return item;
  }));
}

async function refreshLearning(study) {
  const response = await api.get(`/api/admin/studies/${study.id}/learning`);
  if (!response.ok || study !== current) return;
  const l = await response.json();
  renderRows($("preferences"), preferenceColumns(), l.preferences, (p) => p.scene);
  await showSpread(api, $("spread"), study.id);
  renderRows($("versions"), VERSION_COLUMNS, l.versions.slice().reverse(), (v) => v.version);
  $("no-curve").hidden = l.curve_num_data.length > 0;
  const conditions = Object.keys(l.curve_error).sort();
  const data = [l.curve_num_data, ...conditions.map((c) => l.curve_error[c])];
  const key = conditions.join(",");
  if (chart && chart.plbaKey !== key) {
    chart.destroy();
    chart = null;
  }
  if (chart) {
    chart.setData(data);
  } else if (l.curve_num_data.length) {
    const colours = { plba: "#1f6fb2", linear: "#c05621", fixed: "#2f855a",
      last_answer: "#6b46c1" };
    chart = new uPlot({
      width: Math.min(760, $("curve").clientWidth || 760), height: 260,
      scales: { x: { time: false } },
      axes: [{ label: "answers learned (per condition)" },
        { label: "error before learning (scaled MSE)", size: 70,
          values: (u, ticks) => ticks.map((v) => v.toPrecision(2)) }],
      series: [{ label: "answers" }, ...conditions.map((c) => ({
        label: c, stroke: colours[c] || "#555", width: 2, spanGaps: true,
        points: { show: true } }))],
    }, data, $("curve"));
    chart.plbaKey = key;
  }
}

// The forms are built from the vocabulary before anyone can log in.
const ready = vocabulary().then((served) => {
  words = served;
  buildForms();
});
ready.then(() => (token ? enter() : null)).catch(() => {
  if (!words) $("login-error").textContent = "The console cannot be reached; please reload.";
  else logout();
});
