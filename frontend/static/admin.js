// The experimenter's dashboard: log in with the admin token, then studies, live
// sessions, pilots, learning, export and withdrawal over the console's REST API.
import uPlot from "/vendor/uplot/uPlot.esm.js";
import { problemText } from "/static/form.js";

const SCENES = ["narrow_street", "city_block", "bridge", "river", "lake", "park", "forest",
  "county"];
const NUMBERS = ["site_seed", "num_drones", "query_threshold", "query_budget",
  "query_interval_s", "query_timeout_s", "first_query_after_s", "mission_duration_s",
  "speed"];
const INTEGERS = new Set(["site_seed", "num_drones", "query_budget"]);
const OPTIONAL = new Set(["query_threshold"]);  // blank: the server's calibrated default
const BEHAVIOURS = ["inner", "height", "speed", "safety", "formation"];
const $ = (id) => document.getElementById(id);
let token = sessionStorage.getItem("plba-admin") || "";
let studies = [];
let current = null;
let editing = null;
let chart = null;
let timer = null;
let ticks = 0;

async function api(path, options = {}) {
  const response = await fetch(path, {
    ...options,
    headers: { ...(options.headers || {}), Authorization: `Bearer ${token}`,
      ...(options.body ? { "Content-Type": "application/json" } : {}) },
  });
  if (response.status === 401) {
    logout("Your admin token was not accepted; please log in again.");
    throw new Error("not logged in");
  }
  return response;
}

function logout(message = "") {
  token = "";
  sessionStorage.removeItem("plba-admin");
  clearInterval(timer);
  $("app").hidden = true;
  $("login").hidden = false;
  $("login-error").textContent = message;
}

$("login-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  const value = $("token").value.trim();
  if (!value) {
    $("login-error").textContent = "Please enter the admin token.";
    return;
  }
  const response = await fetch("/api/studies", { headers: { Authorization: `Bearer ${value}` } });
  if (!response.ok) {
    $("login-error").textContent = response.status === 401 ? "That token is not right."
      : await problemText(response);
    return;
  }
  token = value;
  sessionStorage.setItem("plba-admin", token);
  await enter();
});
$("logout").addEventListener("click", () => logout());

async function enter() {
  $("login").hidden = true;
  $("app").hidden = false;
  await loadStudies();
  clearInterval(timer);
  timer = setInterval(refresh, 2000);
}

async function loadStudies(select = null) {
  const response = await api("/api/studies");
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
  await refresh(true);
}
$("study-select").addEventListener("change", (e) => choose(e.target.value));

// --- the study form ----------------------------------------------------------------

for (const scene of SCENES) {
  const label = document.createElement("label");
  label.className = "inline";
  label.innerHTML = `<input type="checkbox" name="scene_types" value="${scene}"> `
    + scene.replaceAll("_", " ");
  $("scene-boxes").append(label);
}

function openEditor(study) {
  editing = study;
  $("editor-title").textContent = study ? `Edit “${study.name}”` : "New study";
  const form = $("study-form");
  form.reset();
  clearErrors();
  const config = study ? study.config : null;
  $("f-name").value = study ? study.name : "";
  if (config) {
    for (const name of NUMBERS) $(`f-${name}`).value = config[name];
    $("f-yoked").checked = Boolean(config.yoked);
    $("f-consent_text").value = config.consent_text;
    $("f-prolific_return_url").value = config.prolific_return_url || "";
  } else {
    $("f-consent_text").value = "You will watch a drone swarm search a flooded town and tell "
      + "it how you would like it to behave. Your answers are stored under a pseudonym.";
  }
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
  for (const span of document.querySelectorAll("#study-form [data-field]")) span.textContent = "";
  $("form-error").textContent = "";
}

function fieldError(field, message) {
  const span = document.querySelector(`#study-form [data-field="${field}"]`);
  if (span) span.textContent = message;
  return Boolean(span);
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
    if (OPTIONAL.has(key) && input.value === "") continue;
    if (!input.checkValidity() || input.value === "") {
      fail(`config.${key}`, input, input.validationMessage || "Enter a number.");
    } else {
      config[key] = INTEGERS.has(key) ? parseInt(input.value, 10) : parseFloat(input.value);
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
    ? await api(`/api/admin/studies/${editing.id}`, { method: "PUT", body: JSON.stringify(body) })
    : await api("/api/studies", { method: "POST", body: JSON.stringify(body) });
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

function cell(row, index, text) {
  row.cells[index].textContent = text;
}

function sessionRow(s) {
  const body = $("sessions").tBodies[0];
  let row = body.querySelector(`tr[data-session="${s.session_id}"]`);
  if (!row) {
    row = body.insertRow();
    row.dataset.session = s.session_id;
    for (let i = 0; i < 9; i += 1) row.insertCell();
    const progress = document.createElement("progress");
    progress.max = 1;
    row.cells[3].append(progress, document.createElement("span"));
    const watch = document.createElement("button");
    watch.type = "button";
    watch.className = "secondary";
    watch.textContent = "Watch";
    watch.addEventListener("click",
      () => startWatching(row.dataset.label, row.dataset.watch, row.dataset.session));
    const withdraw = document.createElement("button");
    withdraw.type = "button";
    withdraw.className = "danger";
    withdraw.textContent = "Withdraw";
    withdraw.addEventListener("click", () => withdrawParticipant(row));
    row.cells[8].append(watch, " ", withdraw);
  }
  const label = s.participant_label || s.participant_id;
  Object.assign(row.dataset, { label, watch: s.watch_url, participant: s.participant_id });
  cell(row, 0, label);
  cell(row, 1, s.pilot ? `${s.condition} (pilot)` : s.condition);
  cell(row, 2, s.state.replaceAll("_", " "));
  row.cells[3].firstChild.value = s.progress;
  row.cells[3].lastChild.textContent = ` ${Math.round(s.progress * 100)} %`;
  cell(row, 4, (s.scene || "–").replaceAll("_", " "));
  cell(row, 5, s.answered);
  cell(row, 6, s.expired + (s.pending ? " (1 open)" : ""));
  failuresCell(row.cells[7], s);
  row.cells[8].firstChild.disabled = !["created", "running"].includes(s.state);
  return row;
}

// How many failures were recorded for the session, and the latest causes (newest first).
function failuresCell(td, s) {
  const key = s.latest_failures.map((f) => f.at).join(" ");
  if (td.dataset.key === key && td.dataset.count === String(s.failures)) return;
  td.dataset.key = key;
  td.dataset.count = String(s.failures);
  if (!s.failures) {
    td.replaceChildren("–");
    return;
  }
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
  td.replaceChildren(details);
}

function startWatching(label, url, session) {
  $("watch").hidden = false;
  $("watch-title").textContent = `Watching ${label}`;
  // Watch links carry their issue time, so each refresh brings a new one: reload the
  // view only for another session.
  const view = $("watch-view");
  if (view.dataset.session !== session || !view.getAttribute("src")) {
    view.dataset.session = session;
    view.src = url;
  }
  $("watch").scrollIntoView();
}

function stopWatching() {
  $("watch").hidden = true;
  $("watch-view").removeAttribute("src");
  delete $("watch-view").dataset.session;
}
$("stop-watch").addEventListener("click", stopWatching);

async function withdrawParticipant(row) {
  const label = row.dataset.label;
  if (!window.confirm(`Withdraw ${label}? Every row of their sessions is deleted.`)) return;
  const response = await api(`/api/admin/participants/${row.dataset.participant}/withdraw`,
    { method: "POST" });
  if (!response.ok) {
    $("app-error").textContent = await problemText(response);
    return;
  }
  const done = await response.json();
  const rows = Object.values(done.deleted).reduce((a, b) => a + b, 0);
  $("app-error").textContent = "";
  $("export-status").textContent = `${label} withdrawn: ${rows} rows deleted.`;
  if ($("watch-view").dataset.session === row.dataset.session) stopWatching();
  row.remove();
}

async function refresh(full = false) {
  if (!current) return;
  try {
    const response = await api(`/api/admin/studies/${current.id}/overview`);
    if (!response.ok) throw new Error(await problemText(response));
    const o = await response.json();
    $("study-title").textContent = o.name;
    $("join-url").textContent = o.join_url;
    $("join-url").href = o.join_url;
    $("counts").textContent = `${o.consented} consented · ${o.declined} declined · `
      + `${o.withdrawn} withdrawn · conditions: ${o.config.conditions.join(", ")}`;
    const seen = new Set(o.sessions.map((s) => s.session_id));
    for (const row of [...$("sessions").tBodies[0].rows]) {
      if (!seen.has(row.dataset.session)) row.remove();
    }
    o.sessions.forEach(sessionRow);
    $("no-sessions").hidden = o.sessions.length > 0;
    await refreshPilots();
    ticks += 1;
    if (full || ticks % 3 === 0) await refreshLearning();
    $("app-error").textContent = "";
  } catch (error) {
    if (token) $("app-error").textContent = `Could not refresh: ${error.message}`;
  }
}

// --- export, pilots, learning --------------------------------------------------------

async function exportAs(format) {
  $("export-status").textContent = "Preparing the export …";
  const response = await api(`/api/studies/${current.id}/export?format=${format}`);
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
  const inputs = ["p-sessions", "p-speed", "p-queries"].map($);
  const bad = inputs.find((i) => !i.checkValidity() || i.value === "");
  if (bad) {
    $("pilot-error").textContent = `${bad.labels[0].textContent}: ${bad.validationMessage}`;
    bad.focus();
    return;
  }
  const body = { sessions: parseInt(inputs[0].value, 10), speed: parseFloat(inputs[1].value),
    max_queries: parseInt(inputs[2].value, 10) };
  const response = await api(`/api/admin/studies/${current.id}/pilot`,
    { method: "POST", body: JSON.stringify(body) });
  $("pilot-error").textContent = response.ok ? "" : await problemText(response);
  await refresh();
});

async function refreshPilots() {
  const response = await api(`/api/admin/studies/${current.id}/pilots`);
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

function fmt(value, digits = 1) {
  return Number(value).toFixed(digits);
}

async function refreshLearning() {
  const response = await api(`/api/admin/studies/${current.id}/learning`);
  if (!response.ok) return;
  const l = await response.json();
  $("preferences").tBodies[0].replaceChildren(...l.preferences.map((p) => {
    const row = document.createElement("tr");
    row.innerHTML = `<td></td><td class="num">${p.n}</td>` + BEHAVIOURS.map((b) =>
      `<td class="num">${fmt(p.mean[b], b === "formation" ? 2 : 1)} ± `
      + `${fmt(Math.sqrt(p.var[b]), b === "formation" ? 2 : 1)}</td>`).join("");
    row.cells[0].textContent = p.scene.replaceAll("_", " ");
    return row;
  }));
  $("versions").tBodies[0].replaceChildren(...l.versions.slice().reverse().map((v) => {
    const row = document.createElement("tr");
    const error = v.metrics.error_before;
    row.innerHTML = `<td class="num">${v.version}</td><td></td><td class="num">${v.num_data}</td>`
      + `<td class="num">${error === undefined ? "–" : fmt(error, 4)}</td><td></td><td></td>`;
    row.cells[1].textContent = v.kind;
    row.cells[4].textContent = Object.entries(v.metrics)
      .filter(([k]) => k !== "error_before" && k !== "num_data")
      .map(([k, m]) => `${k} ${typeof m === "number" ? fmt(m, 4) : m}`).join(", ") || "–";
    row.cells[5].textContent = v.created_at.replace("T", " ").slice(0, 19);
    return row;
  }));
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

if (token) enter().catch(() => logout());
