// The study link: consent, instructions with a practice question, then the session.
import { problemText, promptFields } from "/static/form.js";

const studyId = decodeURIComponent(location.pathname.split("/")[2] || "");
const query = new URLSearchParams(location.search);
const who = {};
for (const key of ["PROLIFIC_PID", "STUDY_ID", "SESSION_ID"]) {
  if (query.get(key)) who[key] = query.get(key);
}
let joined = null;
let shownAt = 0;

function show(id) {
  for (const section of document.querySelectorAll("main > section")) {
    section.hidden = section.id !== id;
  }
}

function problem(text) {
  document.getElementById("problem-text").textContent = text;
  show("problem");
}

async function post(path, body) {
  return fetch(path, {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify(body),
  });
}

function goToSession() {
  location.assign(joined.session_url);
}

function instructions() {
  shownAt = performance.now();
  show("instructions");
  document.getElementById("practice-submit").focus();
}

function afterJoin(body) {
  joined = body;
  if (body.practice_done) goToSession();
  else instructions();
}

async function start() {
  const intro = await fetch(`/api/join/${encodeURIComponent(studyId)}`);
  if (!intro.ok) {
    problem(intro.status === 404 ? "This study link is not valid. Please check the link."
      : await problemText(intro));
    return;
  }
  const study = await intro.json();
  document.title = `PLBA · ${study.name}`;
  document.getElementById("study-name").textContent = study.name;
  document.getElementById("consent-text").textContent = study.consent_text;
  document.getElementById("timeout").textContent = Math.round(study.query_timeout_s);
  const resumed = await post(`/api/join/${encodeURIComponent(studyId)}/resume`, who);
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
function full(response) {
  let seconds = Number(response.headers.get("Retry-After")) || 30;
  const counter = document.getElementById("full-seconds");
  counter.textContent = seconds;
  show("full");
  const tick = setInterval(() => {
    seconds = Math.max(0, seconds - 1);
    counter.textContent = seconds;
    if (seconds === 0) {
      clearInterval(tick);
      agree();
    }
  }, 1000);
}

async function agree() {
  const error = document.getElementById("agree-error");
  const response = await post(`/api/join/${encodeURIComponent(studyId)}/consent`,
    { ...who, agree: true });
  if (response.status === 503) {
    full(response);
    return;
  }
  if (!response.ok) {
    show("consent");
    error.textContent = await problemText(response);
    return;
  }
  afterJoin(await response.json());
}

document.getElementById("consent-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  const box = document.getElementById("agree-box");
  const error = document.getElementById("agree-error");
  if (!box.checked) {
    error.textContent = "Please tick the box to agree, or choose not to take part.";
    box.focus();
    return;
  }
  error.textContent = "";
  await agree();
});

document.getElementById("decline").addEventListener("click", async () => {
  const response = await post(`/api/join/${encodeURIComponent(studyId)}/consent`,
    { ...who, agree: false });
  if (!response.ok) {
    document.getElementById("agree-error").textContent = await problemText(response);
    return;
  }
  show("declined");
});

const practice = promptFields(document.getElementById("practice-fields"));

document.getElementById("practice").addEventListener("submit", async (event) => {
  event.preventDefault();
  const error = document.getElementById("practice-error");
  const bad = Object.values(practice).filter((input) => !input.checkValidity());
  if (bad.length) {
    error.textContent = `Please check: ${bad.map((i) => i.labels[0].textContent).join(", ")}`;
    bad[0].focus();
    return;
  }
  const elapsed = (performance.now() - shownAt) / 1000;
  const response = await fetch(`/api/sessions/${joined.session_id}/events`, {
    method: "POST",
    headers: { "Content-Type": "application/json", Authorization: `Bearer ${joined.token}` },
    body: JSON.stringify({ kind: "practice_done", elapsed_s: elapsed }),
  });
  if (!response.ok) {
    error.textContent = await problemText(response);
    return;
  }
  goToSession();
});

start().catch(() => problem("The console cannot be reached. Please check your connection "
  + "and reload this page."));
