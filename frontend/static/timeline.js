// The experimenter's plots, drawn as plain SVG: a session's timeline (five small plots
// of the behaviour flown against simulated time, its scene segments shaded, each answer
// marked with the behaviour asked for) and, per condition, the learning curve with its
// spread across participants (median and quartiles of the error before each answer).
const SVG = "http://www.w3.org/2000/svg";
const WIDTH = 760;
const ROW = 84;
const PAD = { left: 150, right: 12, top: 8, bottom: 18 };
const SCENE_FILL = ["#eef2f7", "#f7f1e6"];
const CONDITION_COLOURS = { plba: "#1f6fb2", linear: "#c05621", fixed: "#2f855a",
  last_answer: "#6b46c1" };

function el(name, attrs = {}, text = "") {
  const node = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, String(v));
  if (text) node.textContent = text;
  return node;
}

const scale = (d0, d1, r0, r1) => (v) => (d1 === d0 ? (r0 + r1) / 2
  : r0 + ((v - d0) / (d1 - d0)) * (r1 - r0));

function axisText(svg, x, y, text, anchor = "end") {
  svg.append(el("text", { x, y, "text-anchor": anchor, "font-size": 10, fill: "#4a5568" }, text));
}

// One behaviour's plot: segments shaded, the flown line, the answers as marks.
function behaviourPlot(term, t, x, timeline) {
  const svg = el("svg", { width: WIDTH, height: ROW, viewBox: `0 0 ${WIDTH} ${ROW}`,
    role: "img", "aria-label": `${term.label} flown against time`,
    "data-behaviour": term.name, class: "timeline-plot" });
  const y = scale(term.low, term.high, ROW - PAD.bottom, PAD.top);
  timeline.segments.forEach((s, i) => {
    const x0 = x(s.start_s);
    const x1 = Math.max(x(s.end_s), x0 + 1);
    const rect = el("rect", { x: x0, y: PAD.top, width: x1 - x0,
      height: ROW - PAD.top - PAD.bottom, fill: SCENE_FILL[i % 2], class: "segment",
      "data-scene": s.scene });
    rect.append(el("title", {}, `${s.scene.replaceAll("_", " ")} ${s.start_s.toFixed(0)}–${s.end_s.toFixed(0)} s`));
    svg.append(rect);
  });
  const points = timeline.samples.filter((s) => s.flown)
    .map((s) => `${x(s.sim_time_s).toFixed(1)},${y(s.flown[term.name]).toFixed(1)}`);
  if (points.length) {
    svg.append(el("polyline", { points: points.join(" "), fill: "none", stroke: "#1d2a38",
      "stroke-width": 1.5, class: "flown" }));
  }
  for (const q of timeline.queries) {
    const qx = x(q.sim_time_s);
    const answered = q.state === "answered" && q.preferred;
    svg.append(el("line", { x1: qx, x2: qx, y1: PAD.top, y2: ROW - PAD.bottom,
      stroke: answered ? "#d53f8c" : "#a0aec0", "stroke-dasharray": answered ? "" : "3 2",
      class: answered ? "answer" : "expired" }));
    if (answered) {
      const mark = el("circle", { cx: qx, cy: y(q.preferred[term.name]), r: 3.5,
        fill: "#d53f8c", class: "answer-mark" });
      mark.append(el("title", {}, `answer at ${q.sim_time_s.toFixed(0)} s: ${q.preferred[term.name]}`));
      svg.append(mark);
    }
  }
  axisText(svg, PAD.left - 6, PAD.top + 9, String(term.high));
  axisText(svg, PAD.left - 6, ROW - PAD.bottom, String(term.low));
  axisText(svg, 4, ROW / 2, term.label.split(" (")[0], "start");
  axisText(svg, PAD.left, ROW - 4, `${t[0].toFixed(0)} s`, "start");
  axisText(svg, WIDTH - PAD.right, ROW - 4, `${t[1].toFixed(0)} s`);
  return svg;
}

// Draw a session's timeline (GET /api/admin/sessions/{id}/timeline) into `container`.
export function drawTimeline(container, timeline, behaviours) {
  container.replaceChildren();
  const times = [...timeline.samples.map((s) => s.sim_time_s),
    ...timeline.queries.map((q) => q.sim_time_s)];
  if (!times.length) {
    container.append(Object.assign(document.createElement("p"),
      { className: "hint", textContent: "No decisions stored yet." }));
    return;
  }
  const t = [Math.min(...times), Math.max(...times)];
  const x = scale(t[0], t[1], PAD.left, WIDTH - PAD.right);
  for (const term of behaviours) container.append(behaviourPlot(term, t, x, timeline));
  const answered = timeline.queries.filter((q) => q.state === "answered").length;
  const legend = document.createElement("p");
  legend.className = "hint";
  legend.textContent = `${timeline.segments.length} scene segments (shaded) · `
    + `${answered} answers (pink: the behaviour asked for) · `
    + `${timeline.queries.length - answered} unanswered (grey dashes) · line: behaviour flown`;
  container.append(legend);
}

// Draw the learning curves with their spread
// (GET /api/admin/studies/{id}/learning-spread) into `container`.
export function drawSpread(container, spread) {
  container.replaceChildren();
  const conditions = Object.keys(spread.conditions).sort();
  const all = conditions.flatMap((c) => spread.conditions[c]);
  if (!all.length) return;
  const height = 220;
  const svg = el("svg", { width: WIDTH, height, viewBox: `0 0 ${WIDTH} ${height}`, role: "img",
    "aria-label": "Prediction error before each answer against answer number: median and quartiles across participants, per condition",
    class: "spread-plot" });
  const n = Math.max(...all.map((p) => p.answer_number));
  const top = Math.max(...all.map((p) => p.q3), 1e-6);
  const x = scale(1, Math.max(n, 2), PAD.left, WIDTH - PAD.right);
  const y = scale(0, top, height - PAD.bottom - 10, PAD.top);
  for (const c of conditions) {
    const points = spread.conditions[c];
    const colour = CONDITION_COLOURS[c] || "#555";
    const band = [...points.map((p) => `${x(p.answer_number)},${y(p.q3)}`),
      ...points.slice().reverse().map((p) => `${x(p.answer_number)},${y(p.q1)}`)];
    svg.append(el("polygon", { points: band.join(" "), fill: colour, "fill-opacity": 0.18,
      stroke: "none", class: "quartiles", "data-condition": c }));
    svg.append(el("polyline", { points: points.map((p) => `${x(p.answer_number)},${y(p.median)}`).join(" "),
      fill: "none", stroke: colour, "stroke-width": 2, class: "median", "data-condition": c }));
    for (const p of points) {
      const dot = el("circle", { cx: x(p.answer_number), cy: y(p.median), r: 3, fill: colour });
      dot.append(el("title", {}, `${c}, answer ${p.answer_number}: median ${p.median.toPrecision(2)}, quartiles ${p.q1.toPrecision(2)}–${p.q3.toPrecision(2)} (${p.participants} participants)`));
      svg.append(dot);
    }
  }
  axisText(svg, PAD.left - 6, PAD.top + 9, top.toPrecision(2));
  axisText(svg, PAD.left - 6, height - PAD.bottom - 10, "0");
  axisText(svg, PAD.left, height - 4, "answer 1", "start");
  axisText(svg, WIDTH - PAD.right, height - 4, `answer ${n}`);
  conditions.forEach((c, i) => axisText(svg, WIDTH - PAD.right, PAD.top + 12 + 13 * i,
    c, "end"));
  container.append(svg);
}

// Fetch and draw a session's timeline; a refusal is shown in `container`.
export async function showTimeline(api, container, sessionId, behaviours) {
  const response = await api.get(`/api/admin/sessions/${sessionId}/timeline`);
  if (!response.ok) {
    container.textContent = `Could not load the timeline (${response.status}).`;
    return;
  }
  drawTimeline(container, await response.json(), behaviours);
}

// Fetch and draw the study's learning curves with their spread.
export async function showSpread(api, container, studyId) {
  const response = await api.get(`/api/admin/studies/${studyId}/learning-spread`);
  if (response.ok) drawSpread(container, await response.json());
}
