// Status bar of the participant's session page: polls the session over REST.
const token = location.pathname.split("/")[2];
const headers = { Authorization: `Bearer ${token}` };
let sessionId = null;
document.getElementById("view").src = `/s/${token}/view/`;

async function lookup() {
  const response = await fetch(`/s/${token}/id`, { headers });
  if (!response.ok) throw new Error(`session lookup failed (${response.status})`);
  sessionId = (await response.json()).session_id;
}

async function poll() {
  try {
    if (sessionId === null) await lookup();
    const response = await fetch(`/api/sessions/${sessionId}`, { headers });
    if (response.ok) {
      const s = await response.json();
      document.getElementById("progress").textContent = `${Math.round(s.progress * 100)} %`;
      document.getElementById("elapsed").textContent = `${Math.round(s.sim_time_s)} s`;
      document.getElementById("scene").textContent = (s.scene || "–").replace("_", " ");
      document.getElementById("answered").textContent = s.queries_answered;
      document.getElementById("state").textContent = s.state.replace("_", " ");
    }
  } catch (error) {
    document.getElementById("state").textContent = "connection lost";
  }
  setTimeout(poll, 1000);
}

poll();
