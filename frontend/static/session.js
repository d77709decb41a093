// The participant's session page: status bar, page events, finish and debrief.
import { problemText } from "/static/form.js";

const token = location.pathname.split("/")[2];
const headers = { Authorization: `Bearer ${token}` };
const $ = (id) => document.getElementById(id);
let sessionId = null;
let ended = false;
$("view").src = `/s/${token}/view/`;

async function lookup() {
  const response = await fetch(`/s/${token}/id`, { headers });
  if (!response.ok) throw new Error(`session lookup failed (${response.status})`);
  sessionId = (await response.json()).session_id;
}

function record(kind, keepalive = false) {
  if (sessionId === null) return;
  fetch(`/api/sessions/${sessionId}/events`, {
    method: "POST",
    headers: { ...headers, "Content-Type": "application/json" },
    body: JSON.stringify({ kind, elapsed_s: performance.now() / 1000 }),
    keepalive,
  }).catch(() => { /* the next poll reports a lost connection */ });
}

async function showDebrief() {
  ended = true;
  const response = await fetch(`/api/sessions/${sessionId}/debrief`, { headers });
  if (!response.ok) throw new Error(await problemText(response));
  const debrief = await response.json();
  if (!debrief.completion_code) return false;
  $("code").textContent = debrief.completion_code;
  if (debrief.return_url) {
    $("return-link").href = debrief.return_url;
    $("return").hidden = false;
  }
  $("finish").disabled = true;
  $("state").textContent = "finished";
  if ($("confirm").open) $("confirm").close();
  $("debrief").showModal();
  return true;
}

function render(s) {
  $("progress").textContent = `${Math.round(s.progress * 100)} %`;
  $("elapsed").textContent = `${Math.round(s.sim_time_s)} s`;
  $("scene").textContent = (s.scene || "–").replaceAll("_", " ");
  $("answered").textContent = s.queries_answered;
  $("state").textContent = s.state.replaceAll("_", " ");
  $("notice").textContent = s.pending_query_id ? "The swarm is waiting for your answer"
    : s.state === "mission_complete" ? "Mission complete: press Finish for your code" : "";
}

async function poll() {
  try {
    if (sessionId === null) await lookup();
    const response = await fetch(`/api/sessions/${sessionId}`, { headers });
    if (response.ok) {
      const s = await response.json();
      render(s);
      if (s.state === "finished" && !ended) await showDebrief();
      if (s.state === "aborted") $("notice").textContent = "The session stopped. Please "
        + "contact the researcher.";
    } else {
      $("notice").textContent = await problemText(response);
    }
  } catch (error) {
    $("state").textContent = "connection lost";
  }
  if (!ended) setTimeout(poll, 1000);
}

$("finish").addEventListener("click", () => {
  $("finish-error").textContent = "";
  $("confirm").showModal();
});
$("finish-no").addEventListener("click", () => $("confirm").close());
$("finish-yes").addEventListener("click", async () => {
  $("finish-yes").disabled = true;
  $("finish-error").textContent = "Saving your answers …";
  try {
    const response = await fetch(`/api/sessions/${sessionId}/finish`, { method: "POST", headers });
    if (!response.ok) throw new Error(await problemText(response));
    await showDebrief();
  } catch (error) {
    $("finish-error").textContent = `${error.message} Nothing is lost; please try again.`;
  } finally {
    $("finish-yes").disabled = false;
  }
});

// Focus and visibility: moving into the 3D view (the iframe) blurs this window, so a
// blur counts only when focus left the page altogether.
window.addEventListener("focus", () => record("page_focus"));
window.addEventListener("blur", () => {
  setTimeout(() => {
    if (document.activeElement !== $("view")) record("page_blur");
  }, 0);
});
document.addEventListener("visibilitychange", () =>
  record(document.visibilityState === "hidden" ? "page_hidden" : "page_visible"));
window.addEventListener("pagehide", () => record("page_closed", true));

poll();
