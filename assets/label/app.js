// reefscout label: the operator's page. Plain JavaScript, no build step, no network beyond
// this page's own API (see src/label/routes.rs for the routes).
"use strict";

const $ = (id) => document.getElementById(id);

// Everything the page knows; `window.label` exposes it to tests and to the console.
const label = {
  site: null,
  image: -1,          // index of the open image in site.images
  imageLoaded: false,
  selection: [],      // clicked patches of the open image, in click order
  undo: [],           // snapshots {image, selection}
  species: null,
  sigma: [0.3, 0.1],
  editVersion: 0,     // bumps on every change of the clicks or thresholds
  overlayVersion: -1, // the editVersion the drawn overlay belongs to
  mapVersion: -1,     // the editVersion the drawn site map belongs to
  scores: null,       // last /api/score answer for the overlay
  cells: null,        // last site map {target, context}
  saved: null,        // last /api/clicks answer, with the species it was saved for
  commandSigma: null, // the thresholds the shown command carries
  crop: null,         // {x, y, side} of the centre crop in the image's own pixels
  orthoSize: null,    // [width, height] of the orthomosaic thumbnail once it has loaded
};
window.label = label;

function status(text) { $("status").textContent = text; }

async function api(path, body) {
  const opts = body === undefined ? {} : {
    method: "POST", headers: {"content-type": "application/json"}, body: JSON.stringify(body),
  };
  const r = await fetch(path, opts);
  const json = await r.json().catch(() => ({error: `${r.status} ${r.statusText}`}));
  if (!r.ok) throw new Error(json.error || `${r.status}`);
  return json;
}

// ---- the image browser ----------------------------------------------------------------

function buildBrowser() {
  const list = $("thumbs");
  label.site.images.forEach((name, i) => {
    const li = document.createElement("li");
    li.dataset.index = i;
    li.title = name;
    const img = document.createElement("img");
    img.loading = "lazy";
    img.alt = name;
    img.src = `/api/thumbs/${encodeURIComponent(name)}`;
    const span = document.createElement("span");
    span.textContent = name;
    li.append(img, span);
    li.addEventListener("click", () => openImage(i));
    list.append(li);
  });
  if (label.site.thumbnail) {
    $("ortho-wrap").hidden = false;
    const ortho = new Image();
    ortho.onload = () => { label.orthoSize = [ortho.naturalWidth, ortho.naturalHeight]; drawOrtho(ortho); };
    ortho.src = "/api/thumbnail";
    $("ortho").addEventListener("click", (e) => {
      const cell = cellAt($("ortho"), e, 1);
      if (cell !== null) openImage(label.site.candidate[cell]);
    });
  }
}

function drawOrtho(img) {
  const c = $("ortho");
  const {rows, cols} = label.site;
  c.width = 400;
  c.height = Math.round(400 * rows / cols);
  const g = c.getContext("2d");
  g.drawImage(img, 0, 0, c.width, c.height);
  g.strokeStyle = "rgba(255,255,255,0.25)";
  g.lineWidth = 1;
  for (let r = 1; r < rows; r++) line(g, 0, r * c.height / rows, c.width, r * c.height / rows);
  for (let k = 1; k < cols; k++) line(g, k * c.width / cols, 0, k * c.width / cols, c.height);
}

function line(g, x0, y0, x1, y1) { g.beginPath(); g.moveTo(x0, y0); g.lineTo(x1, y1); g.stroke(); }

// The cell under a click on a canvas of `panels` grids side by side (null outside).
function cellAt(canvas, e, panels) {
  const rect = canvas.getBoundingClientRect();
  const {rows, cols} = label.site;
  const x = (e.clientX - rect.left) / rect.width * canvas.width;
  const y = (e.clientY - rect.top) / rect.height * canvas.height;
  const layout = canvas.layout || {cell: canvas.width / cols, gap: 0, top: 0};
  for (let p = 0; p < panels; p++) {
    const x0 = p * (cols * layout.cell + layout.gap);
    const col = Math.floor((x - x0) / layout.cell);
    const row = Math.floor((y - layout.top) / layout.cell);
    if (col >= 0 && col < cols && row >= 0 && row < rows) return row * cols + col;
  }
  return null;
}

// ---- the open image ---------------------------------------------------------------------

function snapshot() { return {image: label.image, selection: label.selection.slice()}; }

function openImage(i, fromUndo) {
  const n = label.site.images.length;
  if (i < 0 || i >= n) return;
  if (i === label.image) return;
  if (!fromUndo && label.selection.length) label.undo.push(snapshot());
  label.image = i;
  label.selection = [];
  label.imageLoaded = false;
  label.scores = null;
  label.editVersion++;
  document.querySelectorAll("#thumbs li.current").forEach((li) => li.classList.remove("current"));
  const li = document.querySelector(`#thumbs li[data-index="${i}"]`);
  if (li) { li.classList.add("current"); li.scrollIntoView({block: "nearest"}); }
  const name = label.site.images[i];
  $("image-name").textContent = `${name} (${i + 1}/${n})`;
  const photo = $("photo");
  photo.onload = () => { layoutImage(); label.imageLoaded = true; drawAll(); rescore(); };
  photo.src = `/api/images/${encodeURIComponent(name)}`;
  clearOverlay();
  drawSiteMap();
}

// Places the image so that the store's centre crop fills the stage: the shorter side is
// resized to `size`, then a size×size square is cut at floor((resized − size) / 2).
function layoutImage() {
  const photo = $("photo");
  const w = photo.naturalWidth, h = photo.naturalHeight;
  const size = label.site.size;
  const short = Math.min(w, h);
  const rw = w <= h ? size : Math.floor(w * size / short);
  const rh = h <= w ? size : Math.floor(h * size / short);
  const ox = Math.floor((rw - size) / 2) * w / rw;
  const oy = Math.floor((rh - size) / 2) * h / rh;
  label.crop = {x: ox, y: oy, side: short};
  const stage = $("stage");
  const px = stage.clientWidth;
  const ds = px / short;
  photo.style.width = `${w * ds}px`;
  photo.style.height = `${h * ds}px`;
  photo.style.left = `${-ox * ds}px`;
  photo.style.top = `${-oy * ds}px`;
  for (const id of ["grid", "overlay"]) {
    const c = $(id);
    c.width = px;
    c.height = px;
  }
}

function patchAt(e) {
  const c = $("overlay");
  const rect = c.getBoundingClientRect();
  const g = label.site.grid_side;
  const col = Math.floor((e.clientX - rect.left) / rect.width * g);
  const row = Math.floor((e.clientY - rect.top) / rect.height * g);
  if (col < 0 || col >= g || row < 0 || row >= g) return null;
  return row * g + col;
}

let paint = null; // {add: bool} while dragging

function onPointerDown(e) {
  if (!label.imageLoaded || e.button !== 0) return;
  const p = patchAt(e);
  if (p === null) return;
  label.undo.push(snapshot());
  paint = {add: !label.selection.includes(p)};
  $("overlay").setPointerCapture(e.pointerId);
  applyPaint(p);
  e.preventDefault();
}

function onPointerMove(e) {
  if (!paint) return;
  const p = patchAt(e);
  if (p !== null) applyPaint(p);
}

function onPointerUp() {
  if (!paint) return;
  paint = null;
  rescore();
}

function applyPaint(p) {
  const has = label.selection.includes(p);
  if (paint.add && !has) label.selection.push(p);
  else if (!paint.add && has) label.selection = label.selection.filter((q) => q !== p);
  else return;
  label.editVersion++;
  drawAll();
}

function undo() {
  const last = label.undo.pop();
  if (!last) { status("nothing to undo"); return; }
  if (last.image !== label.image) openImage(last.image, true);
  label.selection = last.selection;
  label.editVersion++;
  drawAll();
  rescore();
}

// ---- drawing ----------------------------------------------------------------------------

function drawAll() {
  drawGrid();
  drawOverlay();
  const n = label.selection.length;
  $("selection").textContent = n ? `${n} patch${n === 1 ? "" : "es"}: ${label.selection.join(", ")}` : "";
}

function drawGrid() {
  const c = $("grid");
  const g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  const n = label.site.grid_side;
  g.strokeStyle = "rgba(255,255,255,0.18)";
  g.lineWidth = 1;
  for (let k = 1; k < n; k++) {
    const v = Math.round(k * c.width / n) + 0.5;
    line(g, v, 0, v, c.height);
    line(g, 0, v, c.width, v);
  }
}

function clearOverlay() {
  const c = $("overlay");
  c.getContext("2d").clearRect(0, 0, c.width, c.height);
}

// A heat colour for a cosine in [0, 1]: transparent blue through orange to opaque yellow.
function heat(s) {
  const t = Math.max(0, Math.min(1, s));
  const r = Math.round(255 * Math.min(1, 0.2 + 1.6 * t));
  const gr = Math.round(255 * Math.max(0, 1.6 * t - 0.6));
  const b = Math.round(255 * Math.max(0, 0.8 - 1.6 * t));
  return `rgba(${r},${gr},${b},${(0.1 + 0.5 * t).toFixed(3)})`;
}

function drawOverlay() {
  const c = $("overlay");
  const g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  const n = label.site.grid_side;
  const cell = c.width / n;
  const box = (p) => [(p % n) * cell, Math.floor(p / n) * cell, cell, cell];
  const s = label.scores;
  if (s && label.selection.length) {
    for (let p = 0; p < n * n; p++) {
      if (s.target[p] <= 0) continue;
      g.fillStyle = heat(s.target[p]);
      g.fillRect(...box(p));
    }
    g.lineWidth = 1.5;
    g.strokeStyle = "#4da3ff";
    for (let p = 0; p < n * n; p++) {
      if (s.classes[p] === 2) { const [x, y, w] = box(p); g.strokeRect(x + 2, y + 2, w - 4, w - 4); }
    }
    g.strokeStyle = "#ffd34d";
    for (let p = 0; p < n * n; p++) {
      if (s.target[p] >= label.sigma[0]) g.strokeRect(...box(p));
    }
  }
  g.lineWidth = 2.5;
  g.strokeStyle = "#ffffff";
  for (const p of label.selection) { const [x, y, w] = box(p); g.strokeRect(x + 1, y + 1, w - 2, w - 2); }
}

function drawSiteMap() {
  const site = label.site;
  if (!site) return;
  const c = $("sitemap");
  const {rows, cols} = site;
  const gap = 8, top = 16;
  const n = site.gt ? 3 : 2;
  const cellPx = Math.max(2, Math.floor((420 - (n - 1) * gap) / (n * cols)));
  c.width = n * cols * cellPx + (n - 1) * gap;
  c.height = rows * cellPx + top;
  c.layout = {cell: cellPx, gap, top, panels: n};
  const g = c.getContext("2d");
  g.fillStyle = "#0e1a22";
  g.fillRect(0, 0, c.width, c.height);
  const cells = label.cells || {target: [], context: []};
  // The ground-truth panel only where the site has ground truth.
  const panels = [
    ["target", cells.target, [255, 90, 95]],
    ["context", cells.context, [77, 163, 255]],
  ];
  if (site.gt) panels.unshift(["ground truth", site.gt[label.species] || [], [61, 220, 132]]);
  g.font = "11px sans-serif";
  panels.forEach(([name, values, rgb], k) => {
    const x0 = k * (cols * cellPx + gap);
    g.fillStyle = "#8aa6b5";
    g.fillText(name, x0, 11);
    const max = Math.max(1e-9, ...values);
    for (let i = 0; i < rows * cols; i++) {
      const v = values[i] || 0;
      const t = v > 0 ? 0.25 + 0.75 * v / max : 0;
      g.fillStyle = t ? `rgba(${rgb[0]},${rgb[1]},${rgb[2]},${t.toFixed(3)})` : "#1d3441";
      g.fillRect(x0 + (i % cols) * cellPx, top + Math.floor(i / cols) * cellPx, cellPx, cellPx);
    }
    g.strokeStyle = "#ffd34d";
    g.lineWidth = 1.5;
    for (let i = 0; i < rows * cols; i++) {
      if (site.candidate[i] === label.image) {
        g.strokeRect(x0 + (i % cols) * cellPx + 0.75, top + Math.floor(i / cols) * cellPx + 0.75, cellPx - 1.5, cellPx - 1.5);
      }
    }
  });
}

// ---- scoring and saving -----------------------------------------------------------------

let inFlight = null;

async function rescore() {
  if (!label.imageLoaded) return;
  const v = label.editVersion;
  const body = {
    image: label.site.images[label.image],
    patches: label.selection.slice(),
    sigma: label.sigma.slice(),
    species: label.species,
  };
  try {
    const overlay = await api("/api/score", {...body, map: false});
    if (v !== label.editVersion) return;
    label.scores = overlay;
    label.overlayVersion = v;
    drawOverlay();
    status(`overlay in ${overlay.timing_ms.overlay.toFixed(1)} ms`);
    // The site map: only the newest request's answer is drawn.
    const mine = {};
    inFlight = mine;
    const full = await api("/api/score", body);
    if (inFlight !== mine || v !== label.editVersion) return;
    label.cells = full.cells;
    label.mapVersion = v;
    drawSiteMap();
    status(`overlay ${full.timing_ms.overlay.toFixed(1)} ms, site map ${full.timing_ms.map.toFixed(0)} ms`);
  } catch (err) {
    status(`error: ${err.message}`);
  }
}

async function save() {
  if (!label.selection.length) { status("nothing to save: click some target patches"); return; }
  try {
    const sigma = label.sigma.slice();
    const r = await api("/api/clicks", {
      species: label.species,
      image: label.site.images[label.image],
      patches: label.selection.slice(),
      sigma,
    });
    label.saved = {...r, species: label.species};
    status(`saved ${r.path}`);
    showCommand(r.command, sigma);
  } catch (err) {
    status(`error: ${err.message}`);
  }
}

function showCommand(text, sigma) {
  const cmd = $("command");
  cmd.hidden = false;
  cmd.textContent = text;
  label.commandSigma = sigma;
}

// After a save, the shown command follows the thresholds of the moment.
let commandTimer = null;
function refreshCommand() {
  if (!label.saved) return;
  clearTimeout(commandTimer);
  commandTimer = setTimeout(async () => {
    const sigma = label.sigma.slice();
    try {
      const r = await api("/api/command", {species: label.saved.species, sigma});
      if (sigma.every((s, k) => s === label.sigma[k])) showCommand(r.command, sigma);
    } catch (err) {
      status(`error: ${err.message}`);
    }
  }, 120);
}

// ---- wiring -----------------------------------------------------------------------------

let sigmaTimer = null;

async function main() {
  const site = await api("/api/site");
  label.site = site;
  label.species = site.species_default;
  label.sigma = site.sigma.slice();
  $("site-name").textContent = `— ${site.name} (${site.rows}×${site.cols} cells, ${site.images.length} images)`;
  const sel = $("species");
  for (const s of site.species) {
    const o = document.createElement("option");
    o.value = o.textContent = s;
    sel.append(o);
  }
  sel.value = label.species;
  sel.addEventListener("change", () => {
    label.species = sel.value;
    label.editVersion++;
    drawSiteMap();
    rescore();
  });
  // The two thresholds: σ_target (index 0) and σ_context (index 1).
  ["sigma-target", "sigma-context"].forEach((id, k) => {
    const slider = $(id);
    const shown = $(`${id}-value`);
    slider.value = label.sigma[k];
    shown.textContent = label.sigma[k].toFixed(2);
    slider.addEventListener("input", () => {
      label.sigma[k] = Number(slider.value);
      shown.textContent = label.sigma[k].toFixed(2);
      label.editVersion++;
      drawOverlay();
      clearTimeout(sigmaTimer);
      sigmaTimer = setTimeout(rescore, 120);
      refreshCommand();
    });
  });
  $("legend-gt").hidden = !site.gt;
  $("undo").addEventListener("click", undo);
  $("save").addEventListener("click", save);
  const ov = $("overlay");
  ov.addEventListener("pointerdown", onPointerDown);
  ov.addEventListener("pointermove", onPointerMove);
  ov.addEventListener("pointerup", onPointerUp);
  ov.addEventListener("pointercancel", onPointerUp);
  $("sitemap").addEventListener("click", (e) => {
    const cell = cellAt($("sitemap"), e, $("sitemap").layout.panels);
    if (cell !== null) openImage(site.candidate[cell]);
  });
  document.addEventListener("keydown", (e) => {
    if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement) return;
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    if (e.key === "ArrowRight") { openImage(label.image + 1); e.preventDefault(); }
    else if (e.key === "ArrowLeft") { openImage(label.image - 1); e.preventDefault(); }
    else if (e.key === "u") { undo(); e.preventDefault(); }
    else if (e.key === "s") { save(); e.preventDefault(); }
  });
  window.addEventListener("resize", () => { if (label.imageLoaded) { layoutImage(); drawAll(); } });
  buildBrowser();
  drawSiteMap();
  label.ready = true;
  status("pick an image, then click patches of the target");
}

main().catch((err) => status(`error: ${err.message}`));
