// itertag label: one image at a time, candidates highlighted; every change
// is PUT to the server at once (which writes labels.json atomically).
"use strict";
const NS = "http://www.w3.org/2000/svg";
const $ = (id) => document.getElementById(id);
const S = {
  dataset: null, index: 0, image: null, marks: new Map(), chosen: null,
  view: null, stretch: false, pictureUrl: null, stretchedUrl: null, busy: false,
};
window.itertag = S; // for tests and the curious

function status(text, kind) {
  const el = $("status");
  el.textContent = text;
  el.className = kind || "";
}

async function api(method, path, body) {
  const r = await fetch(path, {
    method, headers: body ? { "Content-Type": "application/json" } : {},
    body: body ? JSON.stringify(body) : undefined,
  });
  const data = await r.json().catch(() => ({ error: `HTTP ${r.status}` }));
  return { ok: r.ok, status: r.status, data };
}

function ids() { return S.dataset.constellation.markers.map((m) => m.id); }

function firstFreeId(after) {
  const all = ids();
  const start = after == null ? 0 : all.indexOf(after) + 1;
  for (let k = 0; k < all.length; k++) {
    const id = all[(start + k) % all.length];
    if (!S.marks.has(id)) return id;
  }
  return after == null ? all[0] : after;
}

async function loadDataset() {
  const r = await api("GET", "/api/dataset");
  if (!r.ok) { status(r.data.error, "error"); return; }
  S.dataset = r.data;
  $("constellation-name").textContent = `${r.data.constellation.name} (${r.data.constellation.appearance} marks)`;
  const box = $("ids");
  box.innerHTML = "";
  ids().forEach((id, k) => {
    const b = document.createElement("button");
    b.className = "id"; b.dataset.id = id; b.textContent = id;
    b.title = k < 9 ? `choose id ${id} (key ${k + 1})` : `choose id ${id}`;
    b.onclick = () => { choose(id); $("viewer").focus(); };
    box.appendChild(b);
  });
  const hash = parseInt(location.hash.slice(1), 10);
  const first = r.data.images.findIndex((i) => !i.labelled);
  await loadImage(Number.isInteger(hash) ? hash : Math.max(first, 0));
}

function progress() {
  const imgs = S.dataset.images;
  const done = imgs.filter((i) => i.labelled).length;
  $("progress").textContent = `${done} / ${imgs.length} labelled`;
}

async function loadImage(index) {
  const n = S.dataset.images.length;
  index = Math.min(Math.max(index, 0), n - 1);
  const r = await api("GET", `/api/images/${index}`);
  if (!r.ok) { status(r.data.error, "error"); return; }
  S.index = index; S.image = r.data;
  history.replaceState(null, "", `#${index}`);
  S.marks = new Map();
  for (const m of r.data.markers) if (m.visible && m.x != null) S.marks.set(m.id, { x: m.x, y: m.y, difficult: !!m.difficult });
  S.chosen = firstFreeId(null);
  S.view = { x: -0.5, y: -0.5, w: r.data.width || 1, h: r.data.height || 1 };
  S.stretchedUrl = null;
  S.pictureUrl = `/api/images/${index}/image.png`;
  $("picture").setAttribute("width", r.data.width);
  $("picture").setAttribute("height", r.data.height);
  setPicture();
  $("position").textContent = `${index + 1} / ${n}`;
  $("file").textContent = r.data.file;
  status(r.data.error ? `cannot read: ${r.data.error}` : (r.data.labelled ? "labelled" : "not labelled yet"),
    r.data.error ? "error" : "");
  render();
}

function setPicture() {
  const pic = $("picture");
  if (!S.stretch) { pic.setAttribute("href", S.pictureUrl); return; }
  if (S.stretchedUrl) { pic.setAttribute("href", S.stretchedUrl); return; }
  const img = new Image();
  img.onload = () => {
    const c = document.createElement("canvas");
    c.width = img.width; c.height = img.height;
    const g = c.getContext("2d");
    g.drawImage(img, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height);
    const hist = new Array(256).fill(0);
    for (let i = 0; i < d.data.length; i += 4) hist[d.data[i]]++;
    const total = d.data.length / 4;
    let lo = 0, hi = 255, seen = 0;
    for (let v = 0; v < 256; v++) { seen += hist[v]; if (seen >= total * 0.005) { lo = v; break; } }
    seen = 0;
    for (let v = 255; v >= 0; v--) { seen += hist[v]; if (seen >= total * 0.005) { hi = v; break; } }
    const scale = 255 / Math.max(hi - lo, 1);
    for (let i = 0; i < d.data.length; i += 4) {
      const v = Math.min(255, Math.max(0, (d.data[i] - lo) * scale));
      d.data[i] = d.data[i + 1] = d.data[i + 2] = v;
    }
    g.putImageData(d, 0, 0);
    S.stretchedUrl = c.toDataURL();
    if (S.stretch) pic.setAttribute("href", S.stretchedUrl);
  };
  img.src = S.pictureUrl;
}

function el(name, attrs, parent) {
  const e = document.createElementNS(NS, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

function assignedTo(x, y) {
  for (const [id, p] of S.marks) if (Math.hypot(p.x - x, p.y - y) < 1e-6) return id;
  return null;
}

function render() {
  const v = S.view;
  $("canvas").setAttribute("viewBox", `${v.x} ${v.y} ${v.w} ${v.h}`);
  const overlay = $("overlay");
  overlay.innerHTML = "";
  const box = $("viewer").getBoundingClientRect();
  const unit = v.w / Math.max(box.width, 1); // image pixels per screen pixel
  const font = 14 * unit;
  const img = S.image;
  const placed = new Set();
  img.candidates.forEach((c, k) => {
    const id = assignedTo(c.x, c.y);
    const cls = ["cand"];
    if (c.kept) cls.push("kept");
    if (id != null) { cls.push("assigned"); placed.add(id); }
    const circle = el("circle", {
      class: cls.join(" "), cx: c.x, cy: c.y, r: Math.max(c.r * 1.4, 5 * unit),
      "data-index": k, ...(id != null ? { "data-id": id } : {}),
    }, overlay);
    const t = el("title", {}, circle);
    t.textContent = (c.score != null ? `score ${c.score.toFixed(2)}` : "candidate") + (id != null ? `, id ${id}` : "");
    circle.addEventListener("click", (e) => { e.stopPropagation(); clickCandidate(k); });
  });
  for (const [id, p] of S.marks) {
    if (!placed.has(id)) el("circle", { class: "point", cx: p.x, cy: p.y, r: 2.5 * unit, "data-id": id }, overlay);
    const t = el("text", { class: p.difficult ? "label difficult" : "label", x: p.x + 6 * unit, y: p.y - 6 * unit, "font-size": font }, overlay);
    t.textContent = p.difficult ? `${id}?` : id;
  }
  const sug = img.suggestion;
  if (sug && sug.markers.length && !img.labelled) {
    for (const m of sug.markers) {
      el("circle", { class: "suggested", cx: m.x, cy: m.y, r: 9 * unit }, overlay);
      const t = el("text", { class: "label suggested", x: m.x - 14 * unit, y: m.y + 16 * unit, "font-size": font }, overlay);
      t.textContent = m.id;
    }
  }
  $("suggestion").textContent = !sug ? "" :
    sug.source === "model" ? (sug.markers.length ? `model pre-labels: ${sug.markers.length} marks (dashed; a accepts)` : "model: no verified identification here")
      : "filter pre-labels: yellow circles are candidates the filter keeps";
  $("accept").disabled = !(sug && sug.markers.length);
  const split = $("split");
  split.textContent = img.split; split.className = img.split;
  for (const b of document.querySelectorAll("#ids button")) {
    const id = Number(b.dataset.id);
    b.classList.toggle("chosen", id === S.chosen);
    b.classList.toggle("placed", S.marks.has(id));
    b.classList.toggle("difficult", !!(S.marks.get(id) || {}).difficult);
  }
  drawLayout();
  progress();
}

function drawLayout() {
  const svg = $("layout");
  svg.innerHTML = "";
  const ms = S.dataset.constellation.markers;
  const xs = ms.map((m) => m.x_mm), ys = ms.map((m) => m.y_mm);
  const minX = Math.min(...xs), maxX = Math.max(...xs), minY = Math.min(...ys), maxY = Math.max(...ys);
  const s = Math.min(170 / Math.max(maxX - minX, 1e-9), 130 / Math.max(maxY - minY, 1e-9));
  for (const m of ms) {
    const x = 15 + (m.x_mm - minX) * s, y = 15 + (m.y_mm - minY) * s;
    const fill = S.marks.has(m.id) ? "#2ea043" : "#555";
    el("circle", { cx: x, cy: y, r: 7, fill, stroke: m.id === S.chosen ? "#ffd33d" : "none", "stroke-width": 2 }, svg);
    const t = el("text", { x: x + 9, y: y + 4, fill: "#e6e6e6", "font-size": 11 }, svg);
    t.textContent = m.id;
  }
}

function choose(id) { S.chosen = id; render(); }

async function save(extra) {
  const img = S.image;
  const body = {
    revision: img.revision,
    markers: [...S.marks].map(([id, p]) => ({ id, x: p.x, y: p.y, difficult: !!p.difficult })),
    ...(extra || {}),
  };
  status("saving…");
  const r = await api("PUT", `/api/images/${S.index}`, body);
  if (r.ok) {
    Object.assign(img, { revision: r.data.revision, labelled: true, split: r.data.split });
    const entry = S.dataset.images[S.index];
    entry.labelled = true; entry.split = r.data.split; entry.marked = S.marks.size;
    status(`saved (${S.marks.size} marks)`, "saved");
  } else if (r.status === 409) {
    status(r.data.error, "error");
    await loadImage(S.index);
    status(r.data.error, "error");
    return;
  } else {
    status(`not saved: ${r.data.error}`, "error");
  }
  render();
}

function clickCandidate(k) {
  const c = S.image.candidates[k];
  const id = assignedTo(c.x, c.y);
  if (id != null) {
    S.marks.delete(id);
    S.chosen = id;
  } else if (S.chosen != null) {
    S.marks.set(S.chosen, { x: c.x, y: c.y, difficult: false });
    S.chosen = firstFreeId(S.chosen);
  }
  save();
}

function toImage(e) {
  const pt = $("canvas").createSVGPoint();
  pt.x = e.clientX; pt.y = e.clientY;
  return pt.matrixTransform($("canvas").getScreenCTM().inverse());
}

function zoom(factor, cx, cy) {
  const v = S.view;
  if (cx == null) { cx = v.x + v.w / 2; cy = v.y + v.h / 2; }
  const w = Math.min(Math.max(v.w * factor, 8), (S.image.width || 1) * 4);
  const f = w / v.w;
  S.view = { x: cx - (cx - v.x) * f, y: cy - (cy - v.y) * f, w, h: v.h * f };
  render();
}

function fit() { S.view = { x: -0.5, y: -0.5, w: S.image.width || 1, h: S.image.height || 1 }; render(); }

let drag = null;
function setupViewer() {
  const viewer = $("viewer");
  viewer.addEventListener("wheel", (e) => {
    e.preventDefault();
    const p = toImage(e);
    zoom(e.deltaY > 0 ? 1.25 : 0.8, p.x, p.y);
  }, { passive: false });
  viewer.addEventListener("mousedown", (e) => {
    viewer.focus();
    drag = { x: e.clientX, y: e.clientY, view: { ...S.view }, moved: false };
  });
  window.addEventListener("mousemove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    if (Math.abs(dx) + Math.abs(dy) > 3) drag.moved = true;
    if (!drag.moved) return;
    const box = viewer.getBoundingClientRect();
    const unit = Math.max(drag.view.w / box.width, drag.view.h / box.height);
    S.view = { ...drag.view, x: drag.view.x - dx * unit, y: drag.view.y - dy * unit };
    render();
  });
  window.addEventListener("mouseup", (e) => {
    const d = drag; drag = null;
    const onViewer = e.target.closest && e.target.closest("#viewer");
    const onCandidate = e.target.classList && e.target.classList.contains("cand");
    if (d && !d.moved && e.shiftKey && S.chosen != null && onViewer && !onCandidate) {
      const p = toImage(e);
      S.marks.set(S.chosen, { x: p.x, y: p.y, difficult: false });
      S.chosen = firstFreeId(S.chosen);
      save();
    }
  });
  window.addEventListener("resize", render);
}

function setupKeys() {
  document.addEventListener("keydown", (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey || !S.image) return;
    const all = ids();
    if (/^[1-9]$/.test(e.key) && Number(e.key) <= all.length) { choose(all[Number(e.key) - 1]); e.preventDefault(); return; }
    switch (e.key) {
      case "n": case "ArrowRight": loadImage(S.index + 1); break;
      case "p": case "ArrowLeft": loadImage(S.index - 1); break;
      case "u": {
        const imgs = S.dataset.images, n = imgs.length;
        for (let k = 1; k <= n; k++) if (!imgs[(S.index + k) % n].labelled) { loadImage((S.index + k) % n); break; }
        break;
      }
      case "+": case "=": zoom(0.8); break;
      case "-": zoom(1.25); break;
      case "0": fit(); break;
      case "c": S.stretch = !S.stretch; setPicture(); break;
      case "t": save({ split: S.image.split === "train" ? "test" : "train" }); break;
      case "a": acceptSuggestion(); break;
      case "d": toggleDifficult(); break;
      case "Enter": save(); break;
      case "Delete": case "Backspace":
        if (S.chosen != null && S.marks.has(S.chosen)) { S.marks.delete(S.chosen); save(); }
        break;
      default: return;
    }
    e.preventDefault();
  });
}

// Difficult (data contract): the mark is seen but its centre cannot be
// told from the image alone (within 1.5 px of an occluding edge or of the
// frame border, or less than 60% of its disc seen). Neither required nor
// penalised by the evaluation.
function toggleDifficult() {
  const id = S.chosen;
  const p = id != null ? S.marks.get(id) : null;
  if (!p) { status(`place id ${id} first, then mark it difficult`, "error"); return; }
  p.difficult = !p.difficult;
  save();
}

function acceptSuggestion() {
  const sug = S.image.suggestion;
  if (!sug || !sug.markers.length) return;
  S.marks = new Map(sug.markers.map((m) => [m.id, { x: m.x, y: m.y, difficult: false }]));
  save();
}

$("prev").onclick = () => loadImage(S.index - 1);
$("next").onclick = () => loadImage(S.index + 1);
$("next-unlabelled").onclick = () => document.dispatchEvent(new KeyboardEvent("keydown", { key: "u" }));
$("accept").onclick = acceptSuggestion;
$("difficult").onclick = () => { toggleDifficult(); $("viewer").focus(); };
$("confirm").onclick = () => save();
$("contrast").onclick = () => { S.stretch = !S.stretch; setPicture(); };
$("split").onclick = () => save({ split: S.image.split === "train" ? "test" : "train" });
setupViewer();
setupKeys();
loadDataset().catch((e) => status(String(e), "error"));
