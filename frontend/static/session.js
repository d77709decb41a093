// The participant's session page: status bar, the question panel beside the 3D view,
// page events, finish and debrief. The status bar and the panel read one source, the
// session's status (GET /api/sessions/{id}) and its open query.
import { client, problemText, repeat, vocabulary } from "/static/api.js";
import { promptFields } from "/static/form.js";

const token = location.pathname.split("/")[2];
const api = client({ token: () => token });
const $ = (id) => document.getElementById(id);
let sessionId = null;
let ended = false;
let failureShown = false;
const POLL_MS = 1000;
const ACTIVE = new Set(["created", "running"]);

async function lookup() {
  const response = await api.get(`/s/${token}/id`);
  if (!response.ok) throw new Error(`session lookup failed (${response.status})`);
  sessionId = (await response.json()).session_id;
}

// Starting the mission is the page's explicit call: polls only read. The page calls it
// once it has loaded and again whenever a poll finds the mission not running while the
// session is active (paused after an absence, or stopped by a restart), but only while
// the page is visible: a hidden tab does not resume a mission nobody watches. It answers
// with the session's state, as a poll does; the 3D view opens once the mission runs.
function wantsStart(s) {
  return ACTIVE.has(s.state) && !s.mission_running && document.visibilityState === "visible";
}

async function start() {
  const response = await api.post(`/api/sessions/${sessionId}/start`);
  if (response.ok) openView();
  return response;
}

const VIEW_URL = `/s/${token}/view/`;
let hasView = true;  // false on a console without 3D views (PLBA_VIEWER=false)

// The view has drawn frames since it was last opened (its script reports its frame rate
// every 2 s): the scene is on screen, and the console may raise questions once the page
// says so (`view_shown`; asked again if a restarted mission waits for it).
let viewDrawn = false;
let shownSaidAt = -Infinity;

function openView() {
  if (!hasView) {
    $("view").hidden = true;
    $("no-view").hidden = false;
  } else if ($("view").getAttribute("src") !== VIEW_URL) {
    $("view").src = VIEW_URL;
  }
}

// A hidden page lets go of its 3D view: with the view's websocket closed and the page
// gone, the console pauses the mission within seconds (no question expires while nobody
// watches). Back, the poll finds it paused and starts it again, and the view reopens.
function closeView() {
  $("view").src = "about:blank";
  viewDrawn = false;
}

function sayViewShown(s) {
  const now = performance.now();
  if (!s.awaiting_view || !viewDrawn || now - shownSaidAt < 3000) return;
  shownSaidAt = now;
  record("view_shown");
}

function record(kind, keepalive = false) {
  if (sessionId === null) return;
  api.post(`/api/sessions/${sessionId}/events`,
    { kind, elapsed_s: performance.now() / 1000 }, { keepalive })
    .catch(() => { /* the next poll reports a lost connection */ });
}

async function showDebrief() {
  ended = true;
  const response = await api.get(`/api/sessions/${sessionId}/debrief`);
  if (!response.ok) throw new Error(await problemText(response));
  const debrief = await response.json();
  if (!debrief.completion_code) return false;
  $("code").textContent = debrief.completion_code;
  if (debrief.return_url) {
    $("return-link").href = debrief.return_url;
    $("return").hidden = false;
  }
  $("finish").disabled = true;
  put("state", "finished");
  showEnded("Thank you!", "Your answers are saved. You can close this page now.");
  for (const id of ["confirm", "failed"]) if ($(id).open) $(id).close();
  $("debrief").showModal();
  return true;
}

// The mission has ended (its 3D view is closed): a note in place of the view.
function showEnded(title, text) {
  $("view").hidden = true;
  $("no-view").hidden = true;
  put("ended-title", title);
  put("ended-text", text);
  $("ended").hidden = false;
}

async function finish(errorId, button) {
  $(button).disabled = true;
  $(errorId).textContent = "Saving your answers …";
  try {
    const response = await api.post(`/api/sessions/${sessionId}/finish`);
    if (!response.ok) throw new Error(await problemText(response));
    await showDebrief();
  } catch (error) {
    $(errorId).textContent = `${error.message} Nothing is lost; please try again.`;
  } finally {
    $(button).disabled = false;
  }
}

// Writes `text` into the element only when it changes: the scene, state and notice are
// live regions, which a screen reader reads out on every write.
function put(id, text) {
  if ($(id).textContent !== String(text)) $(id).textContent = text;
}

let words = null;
let open = null;  // { id, inputs, deadline } of the question in the panel
let previewTimer = null;
let countdownTimer = null;
let lastFps = null;

const place = (scene) => (scene || "–").replaceAll("_", " ");

// What the swarm flies, in words: formation (the nearest prototype), spacing, height.
function flying(b) {
  if (!b || !words) return "–";
  const f = words.formations.reduce((a, c) => (Math.abs(c.code - b.formation)
    < Math.abs(a.code - b.formation) ? c : a));
  return `${f.label}, ${b.inner.toFixed(0)} m apart, ${b.height.toFixed(0)} m up`;
}

function render(s) {
  put("progress", `${Math.round(s.progress * 100)} %`);
  put("elapsed", `${Math.round(s.sim_time_s)} s`);
  put("scene", place(s.scene));
  put("flying", flying(s.behaviour));
  put("answered", s.queries_answered);
  put("state", s.state.replaceAll("_", " "));
  put("notice", s.pending_query_id ? "The swarm hovers until you answer the question"
    : s.state === "mission_complete" ? "Mission complete: press Finish for your code"
      : s.state === "aborted" ? "The session stopped early: press Finish for your code"
        : s.notice || "");
}

// The open question in the panel beside the view, pre-filled with what the swarm flies.
async function syncQuestion(s) {
  if (open && open.id !== s.pending_query_id) closePanel();
  if (!s.pending_query_id || open) return;
  words ||= await vocabulary();
  const response = await api.get(`/api/sessions/${sessionId}/queries/pending`);
  if (response.status !== 200) return;
  const query = await response.json();
  const fields = $("panel-fields");
  fields.replaceChildren();
  const inputs = promptFields(fields, words, { start: query.current, pictures: true,
    prefix: "q-" });
  // The deadline on this page's clock: the console says how long is left.
  open = { id: query.query_id, inputs, deadline: performance.now() + query.remaining_s * 1000 };
  put("panel-where", `The swarm is over the ${place(query.scene)}.`);
  showCountdown();
  countdownTimer = setInterval(showCountdown, 1000);
  $("panel-error").textContent = "";
  for (const b of words.behaviours) {
    inputs[b.name].addEventListener("input", schedulePreview);
    inputs[b.name].addEventListener("change", schedulePreview);
  }
  $("panel").hidden = false;
  document.body.classList.add("asking");
}

// The time left to answer; at the end the swarm goes on with what the model predicts.
function showCountdown() {
  if (!open) return;
  const left = Math.max(0, Math.ceil((open.deadline - performance.now()) / 1000));
  put("panel-countdown", left > 0 ? `${left} s left to answer`
    : "Time is up: the swarm flies what the model predicts you prefer");
  $("panel-countdown").classList.toggle("urgent", left <= 15);
}

function closePanel() {
  open = null;
  clearTimeout(previewTimer);
  previewTimer = null;
  clearInterval(countdownTimer);
  countdownTimer = null;
  $("panel").hidden = true;
  document.body.classList.remove("asking");
}

function preferred() {
  return Object.fromEntries(words.behaviours.map((b) => [b.name,
    Number(open.inputs[b.name].value)]));
}

// While a behaviour control moves, the view draws a ghost of that formation (at most
// about four times a second).
function schedulePreview() {
  if (previewTimer !== null || !open) return;
  previewTimer = setTimeout(async () => {
    previewTimer = null;
    if (!open) return;
    await api.post(`/api/sessions/${sessionId}/queries/${open.id}/preview`, preferred())
      .catch(() => { /* the ghost is a help, not the answer */ });
  }, 250);
}

async function submitAnswer(event) {
  event.preventDefault();
  if (!open) return;
  // By id: a rating and a behaviour may share a name ("safety").
  const ratings = Object.fromEntries(words.ratings.items.map((r) => [r.name,
    Number($(`q-rating-${r.name}`).value)]));
  const body = { ratings, preferred: preferred() };
  $("panel-submit").disabled = true;
  $("panel-error").textContent = "Sending your answer …";
  try {
    const response = await api.post(
      `/api/sessions/${sessionId}/queries/${open.id}/answer`, body);
    if (response.status === 201 || response.status === 409) {
      closePanel();
      put("notice", response.status === 201 ? "Thank you: the swarm takes up your choice"
        : "This question is no longer open.");
    } else {
      $("panel-error").textContent = await problemText(response);
    }
  } catch (error) {
    $("panel-error").textContent = "The answer could not be sent; please try again.";
  } finally {
    $("panel-submit").disabled = false;
  }
}

// The view's frame rate (view-participant.js): one line when it is low, else nothing.
window.addEventListener("message", (event) => {
  if (event.origin !== location.origin || !event.data || event.data.plba !== "view") return;
  viewDrawn = $("view").getAttribute("src") === VIEW_URL;
  lastFps = event.data.fps;
  const slow = lastFps < 20;
  $("rendering").hidden = !slow;
  put("rendering", !slow ? "" : event.data.software
    ? `No graphics card: the 3D view runs at ${Math.round(lastFps)} frames/s (fine for `
      + "the study)"
    : `The 3D view runs slowly here (${Math.round(lastFps)} frames/s).`);
});

async function poll() {
  let wait = POLL_MS;
  // A hidden page does not poll: a poll would keep the session present while nobody
  // watches (the console pauses it once the page has gone and its view is closed).
  if (document.visibilityState !== "visible" && sessionId !== null) return wait;
  try {
    if (sessionId === null) await lookup();
    let response = await api.get(`/api/sessions/${sessionId}`);
    if (response.ok) {
      let s = await response.json();
      hasView = s.view !== false;
      if (wantsStart(s)) {
        const started = await start();
        // 409: it ended meanwhile (the poll's state below says how); 503: full.
        if (started.ok) s = await started.json();
        else if (started.status !== 409) response = started;
      }
      if (response.ok) {
        if (s.mission_running && ACTIVE.has(s.state)) openView();
        render(s);
        sayViewShown(s);
        await syncQuestion(s);
        if (s.state === "finished" && !ended) await showDebrief();
        if (s.state === "mission_complete") {
          showEnded("The mission is complete", "Press Finish at the top to get your "
            + "completion code.");
        }
        if (s.state === "aborted" && !ended) {
          showEnded("The session stopped early", "Your answers so far are saved. Press "
            + "Finish to get your completion code.");
          if (!failureShown) {
            failureShown = true;
            $("failed").showModal();
          }
        }
      }
    }
    if (response.status === 503) {
      // The console is full: this session is waiting for a free place.
      const seconds = Number(response.headers.get("Retry-After")) || 30;
      put("state", "waiting");
      put("notice", `The study is full right now; trying again in ${seconds} s`);
      wait = seconds * 1000;
    } else if (!response.ok) {
      put("notice", await problemText(response));
    }
  } catch (error) {
    put("state", "connection lost");
  }
  return ended ? false : wait;
}

$("finish").addEventListener("click", () => {
  $("finish-error").textContent = "";
  $("confirm").showModal();
});
$("finish-no").addEventListener("click", () => $("confirm").close());
$("finish-yes").addEventListener("click", () => finish("finish-error", "finish-yes"));
$("failed-finish").addEventListener("click", () => finish("failed-error", "failed-finish"));

// Focus and visibility: moving into the 3D view (the iframe) blurs this window, so a
// blur counts only when focus left the page altogether.
window.addEventListener("focus", () => record("page_focus"));
window.addEventListener("blur", () => {
  setTimeout(() => {
    if (document.activeElement !== $("view")) record("page_blur");
  }, 0);
});
document.addEventListener("visibilitychange", () => {
  const visible = document.visibilityState === "visible";
  record(visible ? "page_visible" : "page_hidden", !visible);
  // Hidden: the view closes and the mission pauses within seconds. Back: the next poll
  // finds it paused (not running) and starts it where it stopped.
  if (!visible && !ended) closeView();
});
window.addEventListener("pagehide", () => record("page_closed", true));
$("question").addEventListener("submit", submitAnswer);

repeat(poll, POLL_MS);
