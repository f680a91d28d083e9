// brickcast viewer page: talks to the server over one WebSocket (see crates/viewer/src/protocol.rs).
'use strict';

const $ = (id) => document.getElementById(id);
const view = $('view');
const ctx = view.getContext('2d');
const tfCanvas = $('tf');
const tfCtx = tfCanvas.getContext('2d');

// What tests and the status line read: frames received, the last header.
const stats = { frames: 0, last: null, lastAt: 0, connected: false, volume: null, errors: [] };
window.brickcast = stats;

// `eye` (patient mm) is the perspective camera's fly-through eye; null orbits the volume's centre.
const cam = { azimuth: 0, elevation: 0, roll: 0, zoom: null, pan: [0, 0], projection: 'orthographic', fov: 30, eye: null };
let fitZoom = 1;          // display pixels per voxel of the last frame (to start wheel zoom from `fit`)
let presets = [];
// The render request's settings the page edits (the server's RenderRequest field names).
let settings = { shading: true, gradient: 'neumann', step: 0.5, classification: 'post', isa: 'auto',
  mode: 'composite', window: null, iso: null, jitter: 0, crop: null, clip: [], labels: null };
// The label volume's labels ({value, name, voxels, color: [r, g, b], opacity, visible}); [] for none.
let labelItems = [];
let shadingCoef = { ambient: 0.15, diffuse: 0.75, specular: 0.3, shininess: 24, min_gradient: 0 };
let gradOpacity = [];     // [magnitude (data units per mm), factor] points; [] for none
let points = [];          // editor points: {x (data units), a, r, g, b}
let basePoints = null;    // points before the window sliders moved them
let tfName = '';
let histogram = null;
let valueRange = [0, 1];
let selected = -1;
let nextId = 1;
const sentAt = new Map(); // view id -> performance.now() when sent

let ws;
function send(msg) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(msg));
}

function connect() {
  ws = new WebSocket(`${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/ws`);
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => { stats.connected = true; setStatus('connected, loading…'); };
  ws.onclose = () => { stats.connected = false; setStatus('disconnected — reload the page'); };
  ws.onmessage = (ev) => {
    if (typeof ev.data === 'string') onText(JSON.parse(ev.data));
    else onFrame(ev.data);
  };
}

function setStatus(s) { $('status').textContent = s; }
function showError(s) { $('error').textContent = s; stats.errors.push(s); }

function onText(m) {
  switch (m.type) {
    case 'hello':
      presets = m.presets;
      for (const k of Object.keys(settings)) settings[k] = m.request[k] ?? null;
      for (const o of $('isa').options) o.disabled = !m.isas.includes(o.value);
      $('preset').innerHTML = presets.map((p) => `<option>${p.name}</option>`).join('') +
        '<option value="">(edited)</option>';
      syncSettingsInputs();
      break;
    case 'volume':
      stats.volume = m.info;
      histogram = m.histogram;
      valueRange = m.info.value_range;
      // The projections' grey window starts as the scan's whole value range.
      // Each scan starts with its own iso value (a third of the way up its value range: 300 HU on a CT from
      // -1000 to 3000) and a grey window over its whole range.
      $('iso').value = Math.round(valueRange[0] + 0.325 * (valueRange[1] - valueRange[0]));
      $('proj-level').value = Math.round((valueRange[0] + valueRange[1]) / 2);
      $('proj-width').value = Math.max(1, Math.round(valueRange[1] - valueRange[0]));
      showInfo(m.info);
      $('load-progress').hidden = true;
      // A new scan comes without labels (the server sends its own, if it has any, next); the server is told.
      {
        const hadLabels = settings.labels !== null;
        labelItems = []; settings.labels = null; $('labels-section').hidden = true;
        if (hadLabels) settingsChanged();
      }
      setTf(m.tf);
      resetView();
      // The iso value, window, crop box and clip plane are the new scan's (fractions of it, or its defaults).
      if ($('crop-on').checked || $('clip-on').checked || $('mode').value !== 'composite') settingsChanged();
      break;
    case 'listing': showListing(m); break;
    case 'labels': showLabels(m.info); break;
    case 'progress': {
      const p = $('load-progress');
      p.hidden = false; p.max = Math.max(1, m.total); p.value = m.done;
      setStatus(`loading ${m.path}: ${m.done}/${m.total}`);
      break;
    }
    case 'error': showError(m.message); $('load-progress').hidden = true; break;
  }
}

function showInfo(i) {
  const f = (v) => (Math.round(v * 1000) / 1000).toString();
  $('info').textContent =
    `${i.name} (${i.format}${i.transfer_syntax ? ', ' + i.transfer_syntax : ''})\n${i.dims.join(' × ')} voxels, ${i.spacing.map(f).join(' × ')} mm\n` +
    `${i.modality || 'modality unknown'}${i.description ? ' — ' + i.description : ''}\n` +
    `values ${f(i.value_range[0])} … ${f(i.value_range[1])}, ${(i.bytes / 1048576).toFixed(0)} MiB`;
}

// ---- frames -------------------------------------------------------------------------------------

let pendingDraw = Promise.resolve();
function onFrame(buf) {
  const dv = new DataView(buf);
  const n = dv.getUint32(0, true);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
  const blob = new Blob([new Uint8Array(buf, 4 + n)], { type: 'image/' + header.format });
  const t0 = sentAt.get(header.id);
  for (const id of sentAt.keys()) if (id <= header.id) sentAt.delete(id);
  pendingDraw = pendingDraw.then(() => createImageBitmap(blob)).then((bmp) => {
    ctx.imageSmoothingEnabled = true;
    ctx.drawImage(bmp, 0, 0, view.width, view.height);
    bmp.close();
    fitZoom = header.zoom;
    stats.frames += 1;
    stats.last = header;
    stats.lastAt = performance.now();
    const rtt = t0 === undefined ? NaN : performance.now() - t0;
    const c = header.counters;
    const all = Math.max(1, c.samples_taken + c.skipped_brick + c.skipped_projection + c.skipped_octree + c.skipped_cic);
    const pct = (v) => (100 * v / all).toFixed(0) + '%';
    stats.warnings = header.warnings || [];
    setStatus((stats.warnings.length ? `warning: ${stats.warnings.join('; ')} | ` : '') +
      `${header.interactive ? 'moving' : 'still'} ${header.width}×${header.height} ${header.isa}` +
      ` step ${header.step} | render ${header.render_ms.toFixed(0)} ms, encode ${header.encode_ms.toFixed(0)} ms,` +
      ` round trip ${rtt.toFixed(0)} ms | samples ${(c.samples_taken / 1e6).toFixed(2)} M,` +
      ` skipped: bricks ${pct(c.skipped_brick)} projection ${pct(c.skipped_projection)}` +
      ` octree ${pct(c.skipped_octree)} CIC ${pct(c.skipped_cic)}`);
  }).catch((e) => showError('cannot show frame: ' + e));
}

// ---- view requests (one per animation frame at most; the server renders the newest) ------------

let wantInteractive = null;
let refineTimer = 0;
const REFINE_MS = 150; // full quality this long after the last movement

function resizeCanvas() {
  const r = view.getBoundingClientRect();
  const w = Math.max(16, Math.floor(r.width)), h = Math.max(16, Math.floor(r.height));
  if (w !== view.width || h !== view.height) { view.width = w; view.height = h; }
}

function requestView(interactive) {
  if (wantInteractive === null) requestAnimationFrame(flushView);
  wantInteractive = wantInteractive === false ? false : interactive;
  clearTimeout(refineTimer);
  if (interactive) refineTimer = setTimeout(() => requestView(false), REFINE_MS);
}

function flushView() {
  const interactive = wantInteractive;
  wantInteractive = null;
  resizeCanvas();
  const id = nextId++;
  sentAt.set(id, performance.now());
  const camera = { azimuth: cam.azimuth, elevation: cam.elevation, roll: cam.roll,
    zoom: cam.zoom === null ? 'fit' : cam.zoom, pan: cam.pan, projection: cam.projection, fov: cam.fov,
    eye: cam.projection === 'perspective' ? cam.eye : null };
  send({ type: 'view', id, camera, width: view.width, height: view.height, interactive });
}

function resetView() {
  Object.assign(cam, { azimuth: 0, elevation: 0, roll: 0, zoom: null, pan: [0, 0], eye: null });
  requestView(false);
}

// The camera's view direction, right and up in patient space (Camera::basis; roll left out: the page has none).
function viewBasis() {
  const az = cam.azimuth * Math.PI / 180, el = cam.elevation * Math.PI / 180;
  const d = [-Math.sin(az) * Math.cos(el), Math.cos(az) * Math.cos(el), -Math.sin(el)];
  const up = [-Math.sin(az) * Math.sin(el), Math.cos(az) * Math.sin(el), Math.cos(el)];
  const right = [d[1] * up[2] - d[2] * up[1], d[2] * up[0] - d[0] * up[2], d[0] * up[1] - d[1] * up[0]];
  return { d, right, up };
}
// A fly step: a hundredth of the volume's diagonal (about 5 mm on a chest CT), mm.
function flyStep() {
  const v = stats.volume;
  if (!v) return 1;
  return 0.01 * Math.hypot(...v.dims.map((n, i) => n * v.spacing[i]));
}
// Moves the perspective eye by `f` steps forward, `r` right and `u` up; the first move starts from where the
// orbiting camera stood (the last frame's eye).
function fly(f, r, u) {
  if (cam.projection !== 'perspective') return false;
  if (cam.eye === null) {
    if (!stats.last || !stats.last.eye) return false;
    cam.eye = stats.last.eye.slice();
  }
  const b = viewBasis(), s = flyStep();
  cam.eye = cam.eye.map((e, i) => e + s * (f * b.d[i] + r * b.right[i] + u * b.up[i]));
  requestView(true);
  return true;
}
const FLY_KEYS = { w: [1, 0, 0], s: [-1, 0, 0], a: [0, -1, 0], d: [0, 1, 0], r: [0, 0, 1], f: [0, 0, -1],
  ArrowUp: [1, 0, 0], ArrowDown: [-1, 0, 0], ArrowLeft: [0, -1, 0], ArrowRight: [0, 1, 0] };
window.addEventListener('keydown', (e) => {
  if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement || e.ctrlKey || e.metaKey) return;
  const k = FLY_KEYS[e.key.length === 1 ? e.key.toLowerCase() : e.key];
  if (!k) return;
  const m = e.shiftKey ? 5 : 1;
  if (fly(k[0] * m, k[1] * m, k[2] * m)) e.preventDefault();
});
function cameraChanged() {
  cam.projection = $('projection').value;
  const fov = Number($('fov').value);
  if (Number.isFinite(fov)) cam.fov = Math.max(1, Math.min(160, fov));
  if (cam.projection !== 'perspective') cam.eye = null;
  for (const e of document.querySelectorAll('.perspective')) e.hidden = cam.projection !== 'perspective';
  requestView(false);
}
$('projection').addEventListener('change', cameraChanged);
$('fov').addEventListener('change', cameraChanged);

let drag = null;
view.addEventListener('contextmenu', (e) => e.preventDefault());
view.addEventListener('pointerdown', (e) => {
  view.setPointerCapture(e.pointerId);
  drag = { x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 2 || e.button === 1 };
});
view.addEventListener('pointermove', (e) => {
  if (!drag) return;
  const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
  drag.x = e.clientX; drag.y = e.clientY;
  if (drag.pan) {
    cam.pan = [cam.pan[0] + dx, cam.pan[1] + dy];
  } else if (cam.eye !== null) {
    // Flying: the eye stays, the view turns (drag right looks right, drag down looks down).
    cam.azimuth = (cam.azimuth - dx * 0.2) % 360;
    cam.elevation = Math.max(-90, Math.min(90, cam.elevation + dy * 0.2));
  } else {
    cam.azimuth = (cam.azimuth - dx * 0.4) % 360;
    cam.elevation = Math.max(-90, Math.min(90, cam.elevation - dy * 0.4));
  }
  requestView(true);
});
const endDrag = () => { if (drag) { drag = null; clearTimeout(refineTimer); requestView(false); } };
view.addEventListener('pointerup', endDrag);
view.addEventListener('pointercancel', endDrag);
view.addEventListener('wheel', (e) => {
  e.preventDefault();
  // Flying, the wheel moves the eye forward and back.
  if (cam.eye !== null && fly(-e.deltaY / 100, 0, 0)) return;
  const z = cam.zoom ?? fitZoom;
  cam.zoom = Math.max(0.01, Math.min(1000, z * Math.pow(1.0015, -e.deltaY)));
  requestView(true);
}, { passive: false });
view.addEventListener('dblclick', resetView);
window.addEventListener('resize', () => requestView(false));

// ---- transfer function editor --------------------------------------------------------------------

function evalPts(pts, x, k) {
  if (x <= pts[0][0]) return pts[0][k];
  const last = pts[pts.length - 1];
  if (x >= last[0]) return last[k];
  let i = 1;
  while (pts[i][0] <= x) i++;
  const a = pts[i - 1], b = pts[i];
  const t = b[0] > a[0] ? (x - a[0]) / (b[0] - a[0]) : 1;
  return a[k] + (b[k] - a[k]) * t;
}

// A TF as the server sends it -> editor points in data units.
function setTf(tf) {
  const toData = tf.units === 'fraction'
    ? (x) => valueRange[0] + x * (valueRange[1] - valueRange[0]) : (x) => x;
  const op = tf.opacity.map((p) => [toData(p[0]), p[1]]);
  const co = tf.color.map((p) => [toData(p[0]), p[1], p[2], p[3]]);
  const xs = [...new Set([...op.map((p) => p[0]), ...co.map((p) => p[0])])].sort((a, b) => a - b);
  points = xs.map((x) => ({ x, a: evalPts(op, x, 1), r: evalPts(co, x, 1), g: evalPts(co, x, 2), b: evalPts(co, x, 3) }));
  tfName = tf.name || '';
  shadingCoef = Object.assign({ ambient: 0.15, diffuse: 0.75, specular: 0.3, shininess: 24, min_gradient: 0 }, tf.shading || {});
  gradOpacity = (tf.gradient_opacity || []).map((p) => p.slice());
  $('gop-on').checked = gradOpacity.length > 0;
  if (gradOpacity.length) { $('gop-g0').value = gradOpacity[0][0]; $('gop-g1').value = gradOpacity[gradOpacity.length - 1][0]; }
  $('min-gradient').value = shadingCoef.min_gradient;
  for (const e of document.querySelectorAll('.gop')) e.hidden = !$('gop-on').checked;
  basePoints = null;
  $('win-level').value = 0; $('win-width').value = 0;
  $('preset').value = presets.some((p) => p.name === tfName) ? tfName : '';
  selected = -1;
  syncSettingsInputs();
  drawTf();
}

function currentTf() {
  return {
    name: tfName, units: 'data',
    opacity: points.map((p) => [p.x, p.a]),
    color: points.map((p) => [p.x, p.r, p.g, p.b]),
    shading: shadingCoef,
    gradient_opacity: gradOpacity,
  };
}

// The gradient opacity ramp and the shading fade from their fields.
function gradientChanged() {
  const g0 = Math.max(0, Number($('gop-g0').value) || 0);
  const g1 = Math.max(g0, Number($('gop-g1').value) || 0);
  gradOpacity = $('gop-on').checked ? [[g0, 0], [g1, 1]] : [];
  for (const e of document.querySelectorAll('.gop')) e.hidden = !$('gop-on').checked;
  const m = Number($('min-gradient').value);
  shadingCoef.min_gradient = Number.isFinite(m) && m >= 0 ? m : 0;
  tfName = 'edited'; $('preset').value = '';
  sendTf();
  requestView(false);
}
['gop-on', 'gop-g0', 'gop-g1', 'min-gradient'].forEach((id) => $(id).addEventListener('change', gradientChanged));

function sendTf() {
  send({ type: 'tf', tf: currentTf() });
  requestView(true);
}

function edited() {
  tfName = 'edited';
  $('preset').value = '';
  basePoints = null;
  $('win-level').value = 0; $('win-width').value = 0;
  drawTf();
  sendTf();
}

const TF_PAD = 6;
function xToPx(x) {
  const [lo, hi] = histogram ? [histogram.lo, histogram.hi] : valueRange;
  return TF_PAD + (x - lo) / Math.max(1e-9, hi - lo) * (tfCanvas.width - 2 * TF_PAD);
}
function pxToX(px) {
  const [lo, hi] = histogram ? [histogram.lo, histogram.hi] : valueRange;
  return lo + (px - TF_PAD) / (tfCanvas.width - 2 * TF_PAD) * (hi - lo);
}
const aToPx = (a) => tfCanvas.height - TF_PAD - a * (tfCanvas.height - 2 * TF_PAD);
const pxToA = (py) => Math.max(0, Math.min(1, (tfCanvas.height - TF_PAD - py) / (tfCanvas.height - 2 * TF_PAD)));
const hex = (p) => '#' + [p.r, p.g, p.b].map((c) => Math.round(c * 255).toString(16).padStart(2, '0')).join('');

function drawTf() {
  const W = tfCanvas.width, H = tfCanvas.height;
  tfCtx.fillStyle = '#000'; tfCtx.fillRect(0, 0, W, H);
  if (histogram) {
    // Log-scale histogram of the volume in data units.
    const n = histogram.counts.length;
    const max = Math.log1p(Math.max(...histogram.counts));
    tfCtx.fillStyle = '#444';
    for (let i = 0; i < n; i++) {
      const h = Math.log1p(histogram.counts[i]) / max * (H - 2 * TF_PAD);
      const x0 = TF_PAD + i / n * (W - 2 * TF_PAD), x1 = TF_PAD + (i + 1) / n * (W - 2 * TF_PAD);
      tfCtx.fillRect(x0, H - TF_PAD - h, Math.max(1, x1 - x0), h);
    }
  }
  if (!points.length) return;
  // The colour ramp along the bottom edge.
  for (let px = TF_PAD; px < W - TF_PAD; px++) {
    const x = pxToX(px);
    const c = ['r', 'g', 'b'].map((k) => Math.round(255 * evalPts(points.map((p) => [p.x, p[k]]), x, 1)));
    tfCtx.fillStyle = `rgb(${c})`;
    tfCtx.fillRect(px, H - TF_PAD, 1, TF_PAD);
  }
  tfCtx.strokeStyle = '#eee'; tfCtx.lineWidth = 1.5;
  tfCtx.beginPath();
  tfCtx.moveTo(0, aToPx(points[0].a));
  points.forEach((p) => tfCtx.lineTo(xToPx(p.x), aToPx(p.a)));
  tfCtx.lineTo(W, aToPx(points[points.length - 1].a));
  tfCtx.stroke();
  points.forEach((p, i) => {
    tfCtx.beginPath();
    tfCtx.arc(xToPx(p.x), aToPx(p.a), i === selected ? 6 : 4.5, 0, 2 * Math.PI);
    tfCtx.fillStyle = hex(p); tfCtx.fill();
    tfCtx.strokeStyle = i === selected ? '#ff0' : '#888'; tfCtx.stroke();
  });
  const s = points[selected];
  $('point-readout').textContent = s ? `${s.x.toFixed(0)}, α ${s.a.toFixed(2)}` : '';
  if (s) $('point-color').value = hex(s);
}

function hit(e) {
  const r = tfCanvas.getBoundingClientRect();
  const px = (e.clientX - r.left) * tfCanvas.width / r.width;
  const py = (e.clientY - r.top) * tfCanvas.height / r.height;
  let best = -1, bd = 81;
  points.forEach((p, i) => {
    const d = (xToPx(p.x) - px) ** 2 + (aToPx(p.a) - py) ** 2;
    if (d < bd) { bd = d; best = i; }
  });
  return { px, py, index: best };
}

let tfDrag = -1;
tfCanvas.addEventListener('contextmenu', (e) => {
  e.preventDefault();
  const h = hit(e);
  if (h.index >= 0 && points.length > 2) { points.splice(h.index, 1); selected = -1; edited(); }
});
tfCanvas.addEventListener('dblclick', (e) => {
  const h = hit(e);
  if (h.index >= 0 && points.length > 2) { points.splice(h.index, 1); selected = -1; edited(); }
});
tfCanvas.addEventListener('pointerdown', (e) => {
  if (e.button !== 0) return;
  const h = hit(e);
  if (h.index < 0) {
    // A new point, coloured as the ramp is there.
    const x = pxToX(h.px);
    const k = (c) => evalPts(points.map((p) => [p.x, p[c]]), x, 1);
    points.push({ x, a: pxToA(h.py), r: k('r'), g: k('g'), b: k('b') });
    points.sort((a, b) => a.x - b.x);
    h.index = points.findIndex((p) => p.x === x);
    edited();
  }
  selected = tfDrag = h.index;
  tfCanvas.setPointerCapture(e.pointerId);
  drawTf();
});
tfCanvas.addEventListener('pointermove', (e) => {
  if (tfDrag < 0) return;
  const h = hit(e);
  const p = points[tfDrag];
  // A point stays between its neighbours, so x keeps ascending.
  const lo = tfDrag > 0 ? points[tfDrag - 1].x : -Infinity;
  const hi = tfDrag < points.length - 1 ? points[tfDrag + 1].x : Infinity;
  p.x = Math.max(lo, Math.min(hi, pxToX(h.px)));
  p.a = pxToA(h.py);
  edited();
});
const endTfDrag = () => { if (tfDrag >= 0) { tfDrag = -1; requestView(false); } };
tfCanvas.addEventListener('pointerup', endTfDrag);
tfCanvas.addEventListener('pointercancel', endTfDrag);

$('point-color').addEventListener('input', (e) => {
  const p = points[selected];
  if (!p) return;
  const v = e.target.value;
  p.r = parseInt(v.slice(1, 3), 16) / 255; p.g = parseInt(v.slice(3, 5), 16) / 255; p.b = parseInt(v.slice(5, 7), 16) / 255;
  edited();
});

$('preset').addEventListener('change', (e) => {
  const p = presets.find((t) => t.name === e.target.value);
  if (p) { setTf(p); sendTf(); requestView(false); }
});

// Window-style quick adjustment: shift every point (level) and scale about their centre (width).
function applyWindow() {
  if (!basePoints) basePoints = points.map((p) => ({ ...p }));
  const span = (histogram ? histogram.hi - histogram.lo : valueRange[1] - valueRange[0]);
  const xs = basePoints.map((p) => p.x);
  const c = (Math.min(...xs) + Math.max(...xs)) / 2;
  const shift = Number($('win-level').value) * span / 2;
  const scale = Math.pow(2, Number($('win-width').value));
  points = basePoints.map((p) => ({ ...p, x: c + (p.x - c) * scale + shift }));
  tfName = 'edited'; $('preset').value = '';
  drawTf();
  sendTf();
}
$('win-level').addEventListener('input', applyWindow);
$('win-width').addEventListener('input', applyWindow);
['win-level', 'win-width'].forEach((id) => $(id).addEventListener('change', () => requestView(false)));

$('save-tf').addEventListener('click', () => {
  download(new Blob([JSON.stringify(currentTf(), null, 2)], { type: 'application/json' }), (tfName || 'tf') + '.json');
});
$('load-tf').addEventListener('change', async (e) => {
  const f = e.target.files[0];
  if (!f) return;
  try {
    const tf = JSON.parse(await f.text());
    if (!Array.isArray(tf.opacity) || !Array.isArray(tf.color)) throw new Error('needs `opacity` and `color` lists');
    setTf(tf); sendTf(); requestView(false);
  } catch (err) { showError(`${f.name}: ${err.message}`); }
  e.target.value = '';
});
$('save-png').addEventListener('click', () => view.toBlob((b) => download(b, 'brickcast.png'), 'image/png'));

function download(blob, name) {
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob); a.download = name; a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

// ---- settings ----------------------------------------------------------------------------------

function syncSettingsInputs() {
  $('shading').checked = settings.shading;
  $('gradient').value = settings.gradient;
  $('step').value = settings.step;
  $('classification').value = settings.classification;
  $('isa').value = settings.isa;
  $('mode').value = settings.mode;
  if (settings.iso !== null) $('iso').value = settings.iso;
  $('jitter').checked = settings.jitter !== null;
  $('crop-on').checked = settings.crop !== null;
  $('clip-on').checked = settings.clip.length > 0;
  $('proj-grey').checked = settings.window !== null;
  if (settings.window) { $('proj-level').value = settings.window.level; $('proj-width').value = settings.window.width; }
  showModeControls();
  $('ka').value = shadingCoef.ambient; $('kd').value = shadingCoef.diffuse;
  $('ks').value = shadingCoef.specular; $('shininess').value = shadingCoef.shininess;
}
// The projections shade and classify nothing of their own: their window replaces shading's controls.
function showModeControls() {
  const projection = ['maximum', 'minimum', 'average'].includes($('mode').value);
  for (const e of document.querySelectorAll('.projection')) e.hidden = !projection;
  for (const e of document.querySelectorAll('.iso')) e.hidden = $('mode').value !== 'isosurface';
  for (const id of ['proj-level', 'proj-width']) $(id).disabled = !$('proj-grey').checked;
  for (const e of document.querySelectorAll('.crop')) e.hidden = !$('crop-on').checked;
  for (const e of document.querySelectorAll('.clip')) e.hidden = !$('clip-on').checked;
}
// The crop box from its sliders (fractions of each voxel axis), in voxel indices; null when off.
function cropRequest() {
  if (!$('crop-on').checked || !stats.volume) return null;
  const dims = stats.volume.dims;
  const min = [], max = [];
  ['x', 'y', 'z'].forEach((a, i) => {
    const u = Number($(`crop-${a}0`).value), v = Number($(`crop-${a}1`).value);
    const n = dims[i] - 1;
    min.push(Math.min(u, v) * n);
    // A box at least a voxel thick (the request wants min < max).
    max.push(Math.max(Math.max(u, v) * n, Math.min(u, v) * n + 1));
  });
  return { space: 'voxel', min, max };
}
// The clip plane: a normal (a patient axis, or the view direction when the plane was set: it stays in the
// patient while the view turns) and a position between the volume's extremes along it; [] when off.
function clipRequest() {
  if (!$('clip-on').checked || !stats.volume) return [];
  let n;
  if ($('clip-normal').value === 'view') {
    // The camera's view direction: what lies beyond the plane, seen from here, is kept.
    n = viewBasis().d;
  } else {
    n = $('clip-normal').value.split(',').map(Number);
  }
  const m = stats.volume.world_from_voxel, dims = stats.volume.dims;
  let lo = Infinity, hi = -Infinity;
  for (let c = 0; c < 8; c++) {
    const v = [c & 1 ? dims[0] - 1 : 0, c & 2 ? dims[1] - 1 : 0, c & 4 ? dims[2] - 1 : 0];
    const p = [0, 1, 2].map((r) => m[r][0] * v[0] + m[r][1] * v[1] + m[r][2] * v[2] + m[r][3]);
    const d = n[0] * p[0] + n[1] * p[1] + n[2] * p[2];
    lo = Math.min(lo, d); hi = Math.max(hi, d);
  }
  return [{ normal: n, d: lo + Number($('clip-pos').value) * (hi - lo) }];
}
// ---- labels ----------------------------------------------------------------------------------------

function showLabels(info) {
  $('load-progress').hidden = true;
  labelItems = info.labels.map((l) => ({ ...l }));
  $('labels-name').textContent = `${info.name}: ${labelItems.length} labels`;
  const ul = $('label-list');
  ul.innerHTML = '';
  for (const l of labelItems) {
    const li = document.createElement('li');
    const on = document.createElement('input');
    on.type = 'checkbox'; on.checked = l.visible; on.id = `label-${l.value}`;
    on.addEventListener('change', () => { l.visible = on.checked; settingsChanged(); });
    const col = document.createElement('input');
    col.type = 'color'; col.id = `label-color-${l.value}`;
    col.value = hex({ r: l.color[0], g: l.color[1], b: l.color[2] });
    col.addEventListener('change', () => {
      const v = col.value;
      l.color = [1, 3, 5].map((i) => parseInt(v.slice(i, i + 2), 16) / 255);
      settingsChanged();
    });
    const name = document.createElement('label');
    name.htmlFor = on.id;
    name.textContent = `${l.value}${l.name ? ' ' + l.name : ''} (${l.voxels} voxels)`;
    li.append(on, col, name);
    ul.appendChild(li);
  }
  $('labels-section').hidden = false;
  $('labels-on').checked = true;
  settingsChanged();
}
// The request's `labels`: how the label volume shows; null when off, without labels, or in a mode that
// does not composite.
function labelsRequest() {
  if (!labelItems.length || !$('labels-on').checked || $('mode').value !== 'composite') return null;
  return { display: $('label-display').value,
    table: labelItems.map((l) => ({ value: l.value, color: l.color, opacity: l.opacity, visible: l.visible })) };
}
function setAllLabels(visible) {
  for (const l of labelItems) { l.visible = visible; $(`label-${l.value}`).checked = visible; }
  settingsChanged();
}
$('labels-all').addEventListener('click', () => setAllLabels(true));
$('labels-none').addEventListener('click', () => setAllLabels(false));
['labels-on', 'label-display'].forEach((id) => $(id).addEventListener('change', settingsChanged));

function settingsChanged() {
  const step = Number($('step').value);
  const level = Number($('proj-level').value), width = Number($('proj-width').value);
  settings = { shading: $('shading').checked, gradient: $('gradient').value,
    step: Number.isFinite(step) ? step : 0.5, classification: $('classification').value, isa: $('isa').value,
    mode: $('mode').value, iso: Number.isFinite(Number($('iso').value)) && $('iso').value !== '' ? Number($('iso').value) : 0,
    jitter: $('jitter').checked ? 0 : null, crop: cropRequest(), clip: clipRequest(),
    window: $('proj-grey').checked ? { level: Number.isFinite(level) ? level : 0, width: Number.isFinite(width) ? width : 1 } : null,
    labels: labelsRequest() };
  showModeControls();
  // The server checks every value (RenderRequest::validate) and answers an error for one out of range.
  send({ type: 'settings', request: settings });
  requestView(false);
}
['shading', 'jitter', 'iso', 'gradient', 'step', 'classification', 'isa', 'proj-grey', 'proj-level', 'proj-width',
  'crop-on', 'crop-x0', 'crop-x1', 'crop-y0', 'crop-y1', 'crop-z0', 'crop-z1', 'clip-on', 'clip-normal', 'clip-pos']
  .forEach((id) => $(id).addEventListener('change', settingsChanged));
// A projection chosen after compositing starts with the grey window (what a MIP is read with).
$('mode').addEventListener('change', () => {
  if (settings.mode === 'composite' && $('mode').value !== 'composite' && $('mode').value !== 'isosurface') $('proj-grey').checked = true;
  settingsChanged();
});
[['ka', 'ambient'], ['kd', 'diffuse'], ['ks', 'specular'], ['shininess', 'shininess']].forEach(([id, key]) =>
  $(id).addEventListener('change', () => {
    const v = Number($(id).value);
    if (Number.isFinite(v) && v >= 0) { shadingCoef[key] = v; sendTf(); requestView(false); }
  }));

// ---- open ----------------------------------------------------------------------------------------

$('open-btn').addEventListener('click', () => {
  const panel = $('open-panel');
  panel.hidden = !panel.hidden;
  if (!panel.hidden) send({ type: 'list', dir: '' });
});
function showListing(m) {
  $('open-dir').textContent = '/' + m.dir;
  const ul = $('open-list');
  ul.innerHTML = '';
  const add = (label, kind, action) => {
    const li = document.createElement('li');
    li.textContent = label; li.className = kind; li.onclick = action; ul.appendChild(li);
  };
  add('built-in phantom (demo)', 'file', () => openScan(':demo'));
  if (m.dir) add('..', 'dir', () => send({ type: 'list', dir: m.dir.split('/').slice(0, -1).join('/') }));
  for (const e of m.entries) {
    if (e.kind === 'dir') add(e.name, 'dir', () => send({ type: 'list', dir: e.path }));
    else if (e.kind === 'dicom') {
      add(e.name + ' (DICOM series)', 'dicom', () => openScan(e.path));
      add(e.name + '/ (browse)', 'dir', () => send({ type: 'list', dir: e.path }));
    } else add(e.name, 'file', () => openScan(e.path));
  }
}
function openScan(path) {
  $('error').textContent = '';
  $('open-panel').hidden = true;
  const p = $('load-progress'); p.hidden = false; p.value = 0;
  // A segmentation opens over the scan shown; anything else replaces it.
  if ($('open-as-labels').checked && path !== ':demo') send({ type: 'labels', path });
  else send({ type: 'open', path });
}

// For tests: nothing requested or in flight, and the opacity points in page coordinates.
stats.settings = () => settings;
stats.labels = () => labelItems.map((l) => ({ ...l }));
stats.camera = () => ({ ...cam });
stats.tf = () => currentTf();
stats.idle = () => sentAt.size === 0 && wantInteractive === null && !drag && tfDrag < 0;
stats.tfPoints = () => {
  const r = tfCanvas.getBoundingClientRect();
  return points.map((p) => [r.left + xToPx(p.x) * r.width / tfCanvas.width,
    r.top + aToPx(p.a) * r.height / tfCanvas.height, p.a]);
};

connect();
