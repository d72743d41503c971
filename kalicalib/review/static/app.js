// kalicalib review: timeline, frame with its court lines as vectors, minimap, corrections.
// Plain JavaScript, no dependencies. Image coordinates are OpenCV's: pixel centres at
// integers, so the frame's <image> sits at (-0.5, -0.5) and SVG units are image pixels.
"use strict";

const SVG_NS = "http://www.w3.org/2000/svg";
const state = {
  info: null, timeline: [], index: 0, view: null, size: [960, 540],
  selected: null,          // index into info.landmarks
  placed: [],              // [{landmark, u, v}]
  fit: null, fitSeq: 0, zoom: null, drag: null,
};
const $ = (id) => document.getElementById(id);

async function api(path, options) {
  const response = await fetch(path, options);
  let body = null;
  try { body = await response.json(); } catch (e) { body = null; }
  if (!response.ok) {
    throw new Error((body && body.detail) || `${response.status} ${response.statusText}`);
  }
  return body;
}

function setStatus(text, isError) {
  const el = $("status");
  el.textContent = text || "";
  el.className = isError ? "error" : "";
}

function el(tag, attrs, parent) {
  const node = document.createElementNS(SVG_NS, tag);
  for (const [k, v] of Object.entries(attrs || {})) node.setAttribute(k, v);
  if (parent) parent.appendChild(node);
  return node;
}

function pointsAttr(points) {
  return points.map((p) => `${p[0]},${p[1]}`).join(" ");
}

// ---------------------------------------------------------------- frames and timeline
function frameAt(index) { return state.timeline[index]; }

function unsure(f) {
  return f.source === "fallback" || f.confidence < state.info.unsure_below;
}

async function loadTimeline() {
  const t = await api("/api/timeline");
  state.timeline = t.frames;
  $("timeline-note").textContent = t.alignment_done ? "" : "measuring line alignment…";
  drawTimeline();
  if (!t.alignment_done) setTimeout(loadTimeline, 3000);
}

async function goTo(index, reload) {
  if (!state.timeline.length) return;
  index = Math.max(0, Math.min(state.timeline.length - 1, index));
  const f = frameAt(index);
  if (!reload && state.view && state.view.frame === f.frame && index === state.index) {
    drawTimeline();  // already shown: keep the points placed so far
    return;
  }
  state.index = index;
  const seq = ++state.fitSeq;
  document.body.dataset.loading = "1";
  let view;
  try {
    view = await api(`/api/frames/${f.frame}`);
  } finally {
    if (seq === state.fitSeq) document.body.dataset.loading = "";
  }
  if (seq !== state.fitSeq) return;  // a later navigation won
  state.view = view;
  state.size = view.image_size;
  state.fit = null;
  state.placed = [];
  if (view.correction) {
    const names = view.correction.landmarks || [];
    view.correction.court_points_cm.forEach((c, i) => {
      const lm = findLandmark(names[i], c);
      state.placed.push({ landmark: lm, u: view.correction.image_points_px[i][0],
                          v: view.correction.image_points_px[i][1] });
    });
    state.fit = view.correction_drawing ? { ...view.correction, ...view.correction_drawing }
      : null;
  }
  const img = $("frame-image");
  img.setAttribute("width", state.size[0]);
  img.setAttribute("height", state.size[1]);
  $("frame-clip-rect").setAttribute("width", state.size[0]);
  $("frame-clip-rect").setAttribute("height", state.size[1]);
  img.setAttribute("href", `/api/frames/${f.frame}/image`);
  state.zoom = null;
  applyZoom();
  drawFrame();
  drawMinimap();
  drawPlaced();
  drawTimeline();
  showFitInfo();
  setStatus(view.correction ? `frame ${f.frame}: corrected (saved ${view.correction.saved_at})`
    : "");
}

function findLandmark(name, court) {
  const list = state.info.landmarks;
  let i = list.findIndex((l) => l.name === name);
  if (i < 0) {
    i = list.findIndex((l) => Math.abs(l.x_cm - court[0]) + Math.abs(l.y_cm - court[1]) < 1);
  }
  return i;
}

function updateHeader() {
  const f = frameAt(state.index);
  const info = $("frame-info");
  info.dataset.frame = f.frame;
  const parts = [`frame ${f.frame} (${state.index + 1} / ${state.timeline.length})`];
  if (f.time_s !== null) parts.push(`${f.time_s.toFixed(2)} s`);
  if (state.info.kind === "video") parts.push(`shot ${f.shot}`);
  parts.push(f.source, `confidence ${f.confidence.toFixed(2)}`);
  if (f.alignment !== null) parts.push(`line alignment ${f.alignment.toFixed(2)}`);
  if (f.corrected) parts.push("corrected");
  info.textContent = parts.join(" · ");
}

function drawTimeline() {
  const canvas = $("timeline");
  const w = canvas.clientWidth, h = canvas.clientHeight;
  canvas.width = w * devicePixelRatio;
  canvas.height = h * devicePixelRatio;
  const g = canvas.getContext("2d");
  g.setTransform(devicePixelRatio, 0, 0, devicePixelRatio, 0, 0);
  g.fillStyle = "#15171a";
  g.fillRect(0, 0, w, h);
  const n = state.timeline.length;
  if (!n) return;
  const step = w / n, band = 18, top = band + 4, plot = h - top - 4;
  state.timeline.forEach((f, i) => {
    const x = i * step;
    g.fillStyle = f.source === "fallback" ? "#c33"
      : `hsl(${Math.round(120 * Math.max(0, Math.min(1, f.confidence)))}, 75%, 42%)`;
    g.fillRect(x, 0, Math.max(step, 1), band);
    if (f.corrected) { g.fillStyle = "#48f"; g.fillRect(x, band - 6, Math.max(step, 2), 6); }
    if (f.cut) { g.fillStyle = "#ff0"; g.fillRect(x, 0, 2, h); }
  });
  const curve = (key, colour) => {
    g.strokeStyle = colour;
    g.lineWidth = 1.5;
    g.beginPath();
    let open = false;
    state.timeline.forEach((f, i) => {
      const value = f[key];
      if (value === null || value === undefined) { open = false; return; }
      const x = (i + 0.5) * step, y = top + plot * (1 - Math.max(0, Math.min(1, value)));
      if (open) g.lineTo(x, y); else g.moveTo(x, y);
      open = true;
    });
    g.stroke();
  };
  g.strokeStyle = "#333";
  g.strokeRect(0, top, w, plot);
  const unsureY = top + plot * (1 - state.info.unsure_below);
  g.setLineDash([3, 3]);
  g.beginPath(); g.moveTo(0, unsureY); g.lineTo(w, unsureY); g.stroke();
  g.setLineDash([]);
  curve("confidence", "#fff");
  curve("alignment", "#3cf");
  g.fillStyle = "rgba(255, 80, 255, 0.95)";
  g.fillRect(state.index * step - 1, 0, Math.max(step, 2) + 2, h);
  updateHeader();
}

$("timeline").addEventListener("click", (event) => {
  const rect = $("timeline").getBoundingClientRect();
  goTo(Math.floor((event.clientX - rect.left) / rect.width * state.timeline.length));
});

function nextUnsure(direction) {
  const n = state.timeline.length;
  for (let k = 1; k < n; k++) {
    const i = state.index + direction * k;
    if (i < 0 || i >= n) break;
    if (unsure(frameAt(i))) return goTo(i);
  }
  setStatus(direction > 0 ? "no unsure frame after this one" : "no unsure frame before this one");
}

function leastConfident() {
  let best = 0;
  state.timeline.forEach((f, i) => {
    if (f.confidence < state.timeline[best].confidence) best = i;
  });
  return goTo(best);
}

// ---------------------------------------------------------------- the frame
function drawLines(group, lines, cls) {
  group.replaceChildren();
  for (const piece of lines || []) {
    const c = cls || (piece.kind === "rim" ? "court-rim" : "court-line");
    el("polyline", { points: pointsAttr(piece.px), class: c }, group);
  }
}

function drawFrame() {
  drawLines($("lines"), state.view ? state.view.lines : []);
  drawLines($("fix-lines"), state.fit ? state.fit.lines : [], "fix-line");
  $("lines").style.opacity = state.fit ? 0.35 : 1;
}

function applyZoom() {
  const [w, h] = state.size;
  const z = state.zoom || { x: -0.5, y: -0.5, w: w, h: h };
  $("frame").setAttribute("viewBox", `${z.x} ${z.y} ${z.w} ${z.h}`);
}

function imagePoint(event) {
  const svg = $("frame");
  const p = svg.createSVGPoint();
  p.x = event.clientX;
  p.y = event.clientY;
  const q = p.matrixTransform(svg.getScreenCTM().inverse());
  return [q.x, q.y];
}

$("frame").addEventListener("wheel", (event) => {
  event.preventDefault();
  const [w, h] = state.size;
  const z = state.zoom || { x: -0.5, y: -0.5, w: w, h: h };
  const [u, v] = imagePoint(event);
  const k = event.deltaY < 0 ? 0.8 : 1.25;
  const nw = Math.min(w, z.w * k), nh = Math.min(h, z.h * k);
  state.zoom = { x: u - (u - z.x) * nw / z.w, y: v - (v - z.y) * nh / z.h, w: nw, h: nh };
  if (nw >= w) state.zoom = null;
  applyZoom();
}, { passive: false });

$("frame").addEventListener("dblclick", () => { state.zoom = null; applyZoom(); });

$("frame").addEventListener("click", (event) => {
  if (state.drag && state.drag.moved) return;
  if (state.selected === null) {
    setStatus("pick a landmark first: from the list or the minimap");
    return;
  }
  const [u, v] = imagePoint(event);
  const existing = state.placed.findIndex((p) => p.landmark === state.selected);
  if (existing >= 0) state.placed[existing] = { landmark: state.selected, u, v };
  else state.placed.push({ landmark: state.selected, u, v });
  state.selected = null;
  changed();
});

function drawPlaced() {
  const group = $("marks");
  group.replaceChildren();
  const r = 7 * (state.zoom ? state.zoom.w / state.size[0] : 1)
    * state.size[0] / Math.max(1, $("frame").clientWidth);
  state.placed.forEach((p, i) => {
    const mark = el("circle", { cx: p.u, cy: p.v, r: Math.max(r, 1.5), class: "mark",
                                id: `mark-${i}`, "data-index": i }, group);
    el("circle", { cx: p.u, cy: p.v, r: Math.max(r / 5, 0.4), class: "mark-dot" }, group);
    const label = el("text", { x: p.u + r * 1.2, y: p.v - r * 1.2, class: "mark-label" }, group);
    label.textContent = String(i + 1);
    mark.addEventListener("pointerdown", (event) => {
      event.stopPropagation();
      state.drag = { index: i, moved: false };
      mark.setPointerCapture(event.pointerId);
    });
    mark.addEventListener("pointermove", (event) => {
      if (!state.drag || state.drag.index !== i) return;
      const [u, v] = imagePoint(event);
      state.placed[i].u = u;
      state.placed[i].v = v;
      state.drag.moved = true;
      mark.setAttribute("cx", u); mark.setAttribute("cy", v);
    });
    mark.addEventListener("pointerup", (event) => {
      mark.releasePointerCapture(event.pointerId);
      const moved = state.drag && state.drag.moved;
      setTimeout(() => { state.drag = null; }, 0);
      if (moved) changed();
    });
    mark.addEventListener("click", (event) => event.stopPropagation());
  });
  const list = $("placed");
  list.replaceChildren();
  state.placed.forEach((p, i) => {
    const li = document.createElement("li");
    const lm = state.info.landmarks[p.landmark];
    li.textContent = `${lm ? lm.name : "?"}: (${p.u.toFixed(1)}, ${p.v.toFixed(1)}) px`;
    const residual = state.fit && state.fit.residuals_px ? state.fit.residuals_px[i] : null;
    if (residual !== null && residual !== undefined) li.textContent += ` · ${residual.toFixed(1)} px`;
    const remove = document.createElement("button");
    remove.textContent = "×";
    remove.title = "remove this point";
    remove.addEventListener("click", () => { state.placed.splice(i, 1); changed(); });
    li.appendChild(remove);
    list.appendChild(li);
  });
  drawLandmarkList();
}

function payload() {
  return {
    court_points_cm: state.placed.map((p) => [state.info.landmarks[p.landmark].x_cm,
                                              state.info.landmarks[p.landmark].y_cm]),
    image_points_px: state.placed.map((p) => [p.u, p.v]),
    landmarks: state.placed.map((p) => state.info.landmarks[p.landmark].name),
  };
}

async function changed() {
  drawPlaced();
  drawMinimap();
  if (state.placed.length < 4) {
    state.fit = null;
    drawFrame();
    showFitInfo();
    return;
  }
  const seq = ++state.fitSeq;
  const frame = frameAt(state.index).frame;
  try {
    const fit = await api(`/api/frames/${frame}/fit`, {
      method: "POST", headers: { "Content-Type": "application/json" },
      body: JSON.stringify(payload()),
    });
    if (seq !== state.fitSeq) return;
    state.fit = fit;
    setStatus("");
  } catch (error) {
    if (seq !== state.fitSeq) return;
    state.fit = null;
    setStatus(error.message, true);
  }
  drawFrame();
  drawPlaced();
  drawMinimap();
  showFitInfo();
}

function showFitInfo() {
  const info = $("fit-info");
  const f = frameAt(state.index);
  if (!state.fit) {
    info.textContent = state.placed.length < 4
      ? `${state.placed.length} of at least 4 landmarks placed` : "no camera fits these points";
    info.dataset.alignment = "";
    return;
  }
  const a = state.fit.line_alignment;
  const before = f && f.alignment !== null ? ` (the registration's: ${f.alignment.toFixed(2)})` : "";
  const rms = Math.sqrt(state.fit.residuals_px.reduce((s, r) => s + r * r, 0)
    / state.fit.residuals_px.length);
  info.textContent = `correction: line alignment ${a === null ? "–" : a.toFixed(2)}${before}` +
    ` · point residuals ${rms.toFixed(2)} px rms`;
  info.dataset.alignment = a === null ? "" : a;
}

async function save() {
  if (state.placed.length < 4) { setStatus("place at least 4 landmarks to save", true); return; }
  const frame = frameAt(state.index).frame;
  try {
    const out = await api("/api/corrections", {
      method: "POST", headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ frame, ...payload() }),
    });
    state.timeline[state.index].corrected = true;
    drawTimeline();
    setStatus(`saved frame ${frame}: ${out.count} corrected frames in ${out.file}`);
    $("status").dataset.saved = frame;
  } catch (error) {
    setStatus(`not saved: ${error.message}`, true);
  }
}

async function deleteSaved() {
  const frame = frameAt(state.index).frame;
  try {
    await api(`/api/corrections/${frame}`, { method: "DELETE" });
    state.timeline[state.index].corrected = false;
    await goTo(state.index, true);
    setStatus(`frame ${frame}: saved correction removed`);
  } catch (error) {
    setStatus(error.message, true);
  }
}

// ---------------------------------------------------------------- minimap and landmarks
function drawMinimap() {
  const info = state.info;
  const [L, W] = info.court_size_cm;
  const mm = $("minimap");
  mm.setAttribute("viewBox", `-300 -300 ${L + 600} ${W + 600}`);
  const court = $("mm-court");
  if (!court.childElementCount) {
    for (const line of info.court_lines_cm) {
      el("polyline", { points: pointsAttr(line), class: "mm-line" }, court);
    }
  }
  const drawing = state.fit || state.view;
  $("mm-fov").setAttribute("points", drawing && drawing.fov_cm ? pointsAttr(drawing.fov_cm) : "");
  const players = $("mm-players");
  players.replaceChildren();
  for (const p of (state.view && state.view.points_cm) || []) {
    el("circle", { cx: p.x_cm, cy: p.y_cm, r: 28, class: "mm-player" }, players);
  }
  const marks = $("mm-landmarks");
  marks.replaceChildren();
  const placed = new Set(state.placed.map((p) => p.landmark));
  info.landmarks.forEach((lm, i) => {
    const cls = ["mm-landmark", placed.has(i) ? "placed" : "", state.selected === i ? "selected" : ""];
    const dot = el("circle", { cx: lm.x_cm, cy: lm.y_cm, r: 30, class: cls.join(" "),
                               id: `mm-lm-${i}` }, marks);
    const title = el("title", {}, dot);
    title.textContent = lm.name;
    dot.addEventListener("click", () => select(i));
  });
}

function drawLandmarkList() {
  const list = $("landmarks");
  const placed = new Set(state.placed.map((p) => p.landmark));
  if (list.childElementCount !== state.info.landmarks.length) {
    list.replaceChildren();
    state.info.landmarks.forEach((lm, i) => {
      const li = document.createElement("li");
      li.id = `lm-${i}`;
      li.dataset.name = lm.name;
      li.textContent = lm.name;
      li.addEventListener("click", () => select(i));
      list.appendChild(li);
    });
  }
  state.info.landmarks.forEach((lm, i) => {
    const li = $(`lm-${i}`);
    li.className = [placed.has(i) ? "placed" : "", state.selected === i ? "selected" : ""].join(" ");
  });
}

function select(i) {
  state.selected = state.selected === i ? null : i;
  const lm = state.info.landmarks[i];
  if (state.selected !== null) setStatus(`click where "${lm.name}" is in the frame`);
  drawLandmarkList();
  drawMinimap();
}

// ---------------------------------------------------------------- keys and start
document.addEventListener("keydown", (event) => {
  if (event.target.tagName === "INPUT") return;
  const step = event.shiftKey ? 10 : 1;
  if (event.key === "ArrowRight") { goTo(state.index + step); event.preventDefault(); }
  else if (event.key === "ArrowLeft") { goTo(state.index - step); event.preventDefault(); }
  else if (event.key === "n") nextUnsure(1);
  else if (event.key === "p") nextUnsure(-1);
  else if (event.key === "l") leastConfident();
  else if (event.key === "s") save();
  else if (event.key === "Escape") { state.selected = null; drawLandmarkList(); drawMinimap(); }
});

$("prev").addEventListener("click", () => goTo(state.index - 1));
$("next").addEventListener("click", () => goTo(state.index + 1));
$("prev-unsure").addEventListener("click", () => nextUnsure(-1));
$("next-unsure").addEventListener("click", () => nextUnsure(1));
$("least").addEventListener("click", leastConfident);
$("save").addEventListener("click", save);
$("clear").addEventListener("click", () => { state.placed = []; changed(); });
$("delete").addEventListener("click", deleteSaved);
window.addEventListener("resize", () => { drawTimeline(); drawPlaced(); });

(async function start() {
  try {
    state.info = await api("/api/info");
    $("folder").textContent = `${state.info.folder} (${state.info.kind}, ${state.info.court})`;
    if (state.info.video_note) setStatus(state.info.video_note);
    await loadTimeline();
    drawLandmarkList();
    await goTo(0);
    document.body.dataset.ready = "1";
  } catch (error) {
    setStatus(error.message, true);
  }
})();
