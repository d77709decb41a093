// The study link: consent, instructions with a practice question, then the session.
import { client, problemText, vocabulary } from "/static/api.js";
import { promptFields, setFieldError } from "/static/form.js";

const studyId = decodeURIComponent(location.pathname.split("/")[2] || "");
const base = `/api/join/${encodeURIComponent(studyId)}`;
const query = new URLSearchParams(location.search);
const who = {};
for (const key of ["PROLIFIC_PID", "STUDY_ID", "SESSION_ID"]) {
  if (query.get(key)) who[key] = query.get(key);
}
const $ = (id) => document.getElementById(id);
const api = client();
let joined = null;
let sessionApi = null;
let shownAt = 0;
let practice = null;

// One section at a time. The page is no live region (it would read every change out):
// a section that appears takes the focus, on its heading unless `focus` is given, so a
// screen reader reads it from there.
function show(id, focus = null) {
  for (const section of document.querySelectorAll("main > section")) {
    section.hidden = section.id !== id;
  }
  (focus || $(id).querySelector("h1"))?.focus();
}

function problem(text) {
  $("problem-text").textContent = text;
  show("problem");
}

function goToSession() {
  location.assign(joined.session_url);
}

function instructions() {
  shownAt = performance.now();
  show("instructions", $("practice-submit"));
}

function afterJoin(body) {
  joined = body;
  sessionApi = client({ token: () => joined.token });
  if (body.practice_done) goToSession();
  else instructions();
}

async function start() {
  const [intro, words] = await Promise.all([api.get(base), vocabulary()]);
  if (!intro.ok) {
    problem(intro.status === 404 ? "This study link is not valid. Please check the link."
      : await problemText(intro));
    return;
  }
  practice = promptFields($("practice-fields"), words);
  const study = await intro.json();
  document.title = `PLBA · ${study.name}`;
  $("study-name").textContent = study.name;
  $("consent-text").textContent = study.consent_text;
  $("timeout").textContent = Math.round(study.query_timeout_s);
  const resumed = await api.post(`${base}/resume`, who);
  if (resumed.ok) {
    afterJoin(await resumed.json());
    return;
  }
  if (resumed.status !== 404) {
    problem(await problemText(resumed));
    return;
  }
  show("consent");
}

// The console runs as many sessions as it allows: say so, count down, and agree again.
// The countdown is no live region: it would be read out every second.
function full(response) {
  let seconds = Number(response.headers.get("Retry-After")) || 30;
  const counter = $("full-seconds");
  counter.textContent = seconds;
  show("full");
  const tick = () => {
    seconds = Math.max(0, seconds - 1);
    counter.textContent = seconds;
    if (seconds === 0) agree();
    else setTimeout(tick, 1000);
  };
  setTimeout(tick, 1000);
}

async function agree() {
  const response = await api.post(`${base}/consent`, { ...who, agree: true });
  if (response.status === 503) {
    full(response);
    return;
  }
  if (!response.ok) {
    setFieldError($("agree-box"), $("agree-error"), await problemText(response));
    show("consent", $("agree-box"));
    return;
  }
  afterJoin(await response.json());
}

$("consent-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  const box = $("agree-box");
  if (!box.checked) {
    setFieldError(box, $("agree-error"),
      "Please tick the box to agree, or choose not to take part.");
    box.focus();
    return;
  }
  setFieldError(box, $("agree-error"), "");
  await agree();
});

$("decline").addEventListener("click", async () => {
  const response = await api.post(`${base}/consent`, { ...who, agree: false });
  if (!response.ok) {
    setFieldError($("agree-box"), $("agree-error"), await problemText(response));
    return;
  }
  show("declined");
});

$("practice").addEventListener("submit", async (event) => {
  event.preventDefault();
  const error = $("practice-error");
  const inputs = Object.values(practice);
  const bad = inputs.filter((input) => !input.checkValidity());
  for (const input of inputs) setFieldError(input, error, "");
  if (bad.length) {
    const text = `Please check: ${bad.map((i) => i.labels[0].textContent).join(", ")}`;
    for (const input of bad) setFieldError(input, error, text);
    bad[0].focus();
    return;
  }
  const elapsed = (performance.now() - shownAt) / 1000;
  const response = await sessionApi.post(`/api/sessions/${joined.session_id}/events`,
    { kind: "practice_done", elapsed_s: elapsed });
  if (!response.ok) {
    error.textContent = await problemText(response);
    return;
  }
  goToSession();
});

start().catch(() => problem("The console cannot be reached. Please check your connection "
  + "and reload this page."));
