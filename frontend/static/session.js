// The participant's session page: status bar, page events, finish and debrief.
import { client, problemText, repeat } from "/static/api.js";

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
  if (response.ok && !$("view").getAttribute("src")) $("view").src = `/s/${token}/view/`;
  return response;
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

function render(s) {
  put("progress", `${Math.round(s.progress * 100)} %`);
  put("elapsed", `${Math.round(s.sim_time_s)} s`);
  put("scene", (s.scene || "–").replaceAll("_", " "));
  put("answered", s.queries_answered);
  put("state", s.state.replaceAll("_", " "));
  put("notice", s.pending_query_id ? "The swarm is waiting for your answer"
    : s.state === "mission_complete" ? "Mission complete: press Finish for your code"
      : s.state === "aborted" ? "The session stopped early: press Finish for your code" : "");
}

async function poll() {
  let wait = POLL_MS;
  try {
    if (sessionId === null) await lookup();
    let response = await api.get(`/api/sessions/${sessionId}`);
    if (response.ok) {
      let s = await response.json();
      if (wantsStart(s)) {
        const started = await start();
        // 409: it ended meanwhile (the poll's state below says how); 503: full.
        if (started.ok) s = await started.json();
        else if (started.status !== 409) response = started;
      }
      if (response.ok) {
        render(s);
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
  record(visible ? "page_visible" : "page_hidden");
  // Back after a long absence the mission may have been paused: the next poll finds it
  // not running and starts it.
});
window.addEventListener("pagehide", () => record("page_closed", true));

repeat(poll, POLL_MS);
