// Asterism live map · the SVG map: landmarks, places, a survey's LEDs with their 2σ ellipses,
// the grid and scale bar, and pan and zoom (drag, pinch, wheel, buttons; app.js adds the keys);
// canvas.js paints the robots under it (robots.js keeps their state), labels.js places every label.
// World units are metres (x right, y up, θ counter-clockwise); screen units are CSS pixels.
// #world holds what scales with the map (grid lines, regions, a survey's ellipses) under one
// y-flipping transform; #overlay holds what keeps its size (labels, LEDs) in overlay pixels,
// (x·s, −y·s) for world (x, y) at s px/m, under a translation: a pan moves only that
// translation, and the overlay's content is laid out again only when the zoom changes.
import { num, hasRegion, ellipse2SigmaXY, label } from './api.js';
import { onFrame, requestFrame } from './frame.js';
import { hideLabel } from './labels.js';

const SVGNS = 'http://www.w3.org/2000/svg';
const MIN_SCALE = 2, MAX_SCALE = 3000;   // px per metre
export const ZOOM_STEP = 1.5;            // zoom factor of the buttons and keys
const FIT_MARGIN = { left: 56, right: 72, top: 48, bottom: 84 };   // px: clear of the buttons, scale and legend
const SURVEY_MARK_R = 7, SURVEY_FLAG_R = 11;   // px: a survey LED's marker ring; the ring of a changed landmark's
const LANDMARK_IDS_MIN_SCALE = 40;   // px per metre: landmark ids are shown from this zoom on
const LABEL_MARGIN = 60;             // px beyond the visible area where labels are still placed
// Palette names tuned to glow on the dark map; other CSS colour names pass through.
const LED_COLOURS = { red: '#ff5a5f', green: '#3ddc84', blue: '#4f8cff', yellow: '#ffd23f',
  white: '#f4f6ff', orange: '#ff9f43', cyan: '#34e0e8', magenta: '#ff5cd6', purple: '#a970ff' };

const view = { s: 60, cx: 0, cy: 0, w: 800, h: 600 };   // s: px per metre; (cx, cy): centre, m
let laidOutAt = null;     // the scale the overlay's content was last laid out for
let landmarks = [];       // [{ id, g, link, leds: [{ led, halo, dot }], label, at }]
let places = [];          // the map's places, as served
let hooks = { scaled: () => {}, panned: () => {}, points: () => [], robotAt: () => null,
  hover: () => {} };   // see initView
let surveyMarks = [];     // the survey overlay: [{ led, g }], each LED's marker (screen)
let surveyLabels = [];    // ... and [{ text, leds }], each added or moved landmark's label (screen)

// ---------- helpers ----------
const $ = (id) => document.getElementById(id);
export const deg = (rad) => rad * 180 / Math.PI;
export const f3 = (v) => Number(v).toFixed(3);
/** Metres as millimetres with one decimal. */
const mm = (m) => (num(m) ? (m * 1000).toFixed(1) : '—');
/** An SVG element with attributes, appended to `parent` when given. */
export function svgEl(tag, attrs, parent) {
  const e = document.createElementNS(SVGNS, tag);
  for (const k in attrs) e.setAttribute(k, attrs[k]);
  return parent ? parent.appendChild(e) : e;
}
function ledColour(name) {
  const n = String(name || '').toLowerCase();
  return LED_COLOURS[n] || (CSS.supports('color', n) ? n : '#cbd5e1');
}
/** A stable hue for a place id, away from the status colours (blues, violets, cyans, pinks). */
export function hue(id) {
  let h = 0;
  for (const ch of id) h = (h * 31 + ch.charCodeAt(0)) >>> 0;
  return [212, 262, 188, 292, 236, 320, 200, 276][h % 8];
}

// ---------- world ↔ screen ↔ overlay, grid, scale ----------
function toScreen(x, y) { return [view.w / 2 + (x - view.cx) * view.s, view.h / 2 - (y - view.cy) * view.s]; }
function toWorld(px, py) { return [view.cx + (px - view.w / 2) / view.s, view.cy - (py - view.h / 2) / view.s]; }
/** The view: { s px/m, cx, cy (m, the centre), w, h (px, the map's size) }, read only. */
export const viewNow = () => view;
/** World (x, y) m in overlay pixels. */
export const toOverlay = (x, y) => [x * view.s, -y * view.s];
/** The overlay's translation: screen = overlay + shift. */
const shift = () => [view.w / 2 - view.cx * view.s, view.h / 2 + view.cy * view.s];
/** What sits over the map (buttons, scale, legend): no label goes under them. */
const CONTROLS = ['.map-tools', '.map-foot', '.legend'];
let controls = [];   // their boxes, screen px, as of the last resize
function measureControls(wrap) {
  controls = CONTROLS.flatMap((q) => [...document.querySelectorAll(q)]).map((e) => e.getBoundingClientRect())
    .filter((b) => b.width && b.height)
    .map((b) => ({ x: b.left - wrap.left, y: b.top - wrap.top, w: b.width, h: b.height }));
}
/** Those boxes in overlay pixels. */
export function overlayObstacles() {
  const [tx, ty] = shift();
  return controls.map((b) => ({ x: b.x - tx, y: b.y - ty, w: b.w, h: b.h }));
}
/** The visible area, with a margin, in overlay pixels: where labels are placed. */
export function overlayBounds() {
  const [tx, ty] = shift(), m = LABEL_MARGIN;
  return { x0: -tx - m, y0: -ty - m, x1: view.w - tx + m, y1: view.h - ty + m };
}
const clampScale = (s) => Math.min(MAX_SCALE, Math.max(MIN_SCALE, s));
/** The smallest "nice" step (1, 2 or 5 × 10^k) of at least `min`. */
function niceStep(min) {
  const p = Math.pow(10, Math.floor(Math.log10(min)));
  return [1, 2, 5, 10].map((k) => k * p).find((s) => s >= min);
}
/** Redraws what depends on the view: the world transform (y flipped), the overlay's
 *  translation (and its content when the zoom changed), the grid and the scale bar. */
function applyView() {
  const { s, cx, cy, w, h } = view, [tx, ty] = shift();
  $('world').setAttribute('transform', `matrix(${s} 0 0 ${-s} ${w / 2 - cx * s} ${h / 2 + cy * s})`);
  $('overlay').setAttribute('transform', `translate(${tx.toFixed(1)} ${ty.toFixed(1)})`);
  if (laidOutAt !== s) {
    laidOutAt = s;
    placeLandmarks(); placeSurvey(); hooks.scaled();
  }
  renderGrid();
  const m = niceStep(90 / s);   // a scale bar of a nice length, about 90 px long
  $('scale-bar').style.width = `${Math.round(m * s)}px`;
  $('scale-label').textContent = m >= 1 ? `${m} m` : `${Math.round(m * 100)} cm`;
}
let viewQueued = false;
/** applyView in the next frame, once however often asked. */
function requestView() { viewQueued = true; requestFrame(); }
onFrame('view', () => { if (viewQueued) { viewQueued = false; applyView(); } });
/** Centres the view on world point (x, y) m, the zoom kept (following a robot). */
export function centreOn(x, y) {
  if (Math.abs(x - view.cx) * view.s < 0.5 && Math.abs(y - view.cy) * view.s < 0.5) return;
  view.cx = x; view.cy = y;
  requestView();
}
let gridLabels = [];   // [{ el, text, at }]: the grid's edge labels, placed with the others
/** The metre grid over the visible area (lines ≥ 40 px and ≥ 1 m apart) with edge labels. */
function renderGrid() {
  const grid = $('grid'), labels = $('grid-labels'), [tx, ty] = shift();
  grid.textContent = ''; labels.textContent = ''; gridLabels = [];
  const step = niceStep(Math.max(1, 40 / view.s));
  const [x0, y1] = toWorld(0, 0), [x1, y0] = toWorld(view.w, view.h);
  const text = (x, y, m) => {
    const el = svgEl('text', { class: 'label grid-label' }, labels);
    gridLabels.push({ el, text: `${+m.toFixed(6)} m`, kind: 'fixed', at: [x - tx, y - ty] });
  };
  for (let i = Math.ceil(x0 / step); i * step <= x1; i++) {
    svgEl('line', { x1: i * step, y1: y0, x2: i * step, y2: y1, class: i ? '' : 'axis' }, grid);
    const px = toScreen(i * step, 0)[0] + 4;
    if (px > 40 && px < view.w - 80) text(px, 14, i * step);   // not in the corner or under the buttons
  }
  for (let i = Math.ceil(y0 / step); i * step <= y1; i++) {
    svgEl('line', { x1: x0, y1: i * step, x2: x1, y2: i * step, class: i ? '' : 'axis' }, grid);
    const py = toScreen(0, i * step)[1] - 4;
    if (py > 30 && py < view.h - 48) text(6, py, i * step);     // not in the corner or over the footer
  }
}

// ---------- zoom and fit ----------
/** Zooms by `factor` keeping the world point under screen point (px, py) in place. */
function zoomAt(px, py, factor) {
  const [wx, wy] = toWorld(px, py);
  view.s = clampScale(view.s * factor);
  view.cx = wx - (px - view.w / 2) / view.s; view.cy = wy + (py - view.h / 2) / view.s;
  requestView();
}
/** Zooms by `factor` about the centre of the map. */
export const zoomCentre = (factor) => zoomAt(view.w / 2, view.h / 2, factor);
/** Fits the view to world points [[x, y]…] inside FIT_MARGIN, centred in the free area. */
function fitTo(pts) {
  if (!pts.length) { Object.assign(view, { s: 60, cx: 0, cy: 0 }); requestView(); return; }
  const { left, right, top, bottom } = FIT_MARGIN, xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  view.s = clampScale(Math.min((view.w - left - right) / Math.max(x1 - x0, 1), (view.h - top - bottom) / Math.max(y1 - y0, 1)));
  view.cx = (x0 + x1) / 2 + (right - left) / 2 / view.s;
  view.cy = (y0 + y1) / 2 + (top - bottom) / 2 / view.s;
  requestView();
}
/** Fits the LEDs and place regions, plus the robots with `withRobots` (or when there are none). */
export function fitMap(withRobots) {
  const pts = [];
  for (const m of landmarks) for (const { led } of m.leds) pts.push([led.x, led.y]);
  for (const p of places) for (const q of p.region || []) pts.push(q);
  if (withRobots || !pts.length) pts.push(...hooks.points());
  fitTo(pts);
}

// ---------- input: drag, pinch, wheel, buttons ----------
const pointers = new Map();   // pointerId → [px, py]
let gesture = null;           // the view and the pointers when the current gesture (re)started
let dragged = false;          // the last press moved, so its click selects nothing
function localPoint(e) { const b = $('map').getBoundingClientRect(); return [e.clientX - b.left, e.clientY - b.top]; }
function startGesture() {
  gesture = { s: view.s, cx: view.cx, cy: view.cy, pts: [...pointers.values()].map((p) => p.slice()) };
}
/** One pointer pans; two pinch, zooming about their moving midpoint. */
function onPointerMove(e) {
  if (!pointers.size && e.pointerType === 'mouse' && e.target.closest && e.target.closest('#map')) {
    const at = localPoint(e), [x, y] = toWorld(...at);
    $('cursor-pos').textContent = `x ${x.toFixed(2)} m · y ${y.toFixed(2)} m`;
    hover(hooks.robotAt(...at));
  }
  if (!pointers.has(e.pointerId) || !gesture) return;
  pointers.set(e.pointerId, localPoint(e));
  const now = [...pointers.values()], g = gesture;
  if (now.length === 1 && g.pts.length === 1) {
    const dx = now[0][0] - g.pts[0][0], dy = now[0][1] - g.pts[0][1];
    if (Math.hypot(dx, dy) > 4 && !dragged) { dragged = true; $('map').classList.add('dragging'); hooks.panned(); }
    view.cx = g.cx - dx / g.s; view.cy = g.cy + dy / g.s;
  } else if (now.length >= 2 && g.pts.length >= 2) {
    const mid = (p) => [(p[0][0] + p[1][0]) / 2, (p[0][1] + p[1][1]) / 2];
    const dist = (p) => Math.hypot(p[0][0] - p[1][0], p[0][1] - p[1][1]) || 1;
    const [m0, m1] = [mid(g.pts), mid(now)];
    const wx = g.cx + (m0[0] - view.w / 2) / g.s, wy = g.cy - (m0[1] - view.h / 2) / g.s;
    view.s = clampScale(g.s * dist(now) / dist(g.pts));
    view.cx = wx - (m1[0] - view.w / 2) / view.s; view.cy = wy + (m1[1] - view.h / 2) / view.s;
    dragged = true;
  }
  requestView();
}
let hovered = null;   // the id of the robot under the pointer, as last told
/** Tells the page which robot the pointer is over (null: none) when that changed. */
function hover(id) {
  if (id === hovered) return;
  hovered = id;
  $('map').classList.toggle('on-robot', !!id);
  hooks.hover(id);
}
function onPointerUp(e) {
  if (!pointers.delete(e.pointerId)) return;
  if (pointers.size) startGesture(); else { gesture = null; $('map').classList.remove('dragging'); }
}
/**
 * Wires the map's input. `on`: { select(id) when a robot is clicked, hover(id or null) as the
 * pointer enters and leaves one, panned() when the operator drags the map, scaled() after the
 * zoom changed (the overlay's content is laid out again), points() the robots' world positions
 * for the fit, robotAt(px, py) the id of the robot drawn at that map point (px) or null }.
 */
export function initView(on) {
  hooks = { ...hooks, ...on };
  const onSelect = on.select, map = $('map');
  map.addEventListener('pointerdown', (e) => {
    if (e.pointerType === 'mouse' && e.button !== 0) return;
    pointers.set(e.pointerId, localPoint(e)); dragged = false; startGesture();
  });
  window.addEventListener('pointermove', onPointerMove);
  window.addEventListener('pointerup', onPointerUp);
  window.addEventListener('pointercancel', onPointerUp);
  map.addEventListener('wheel', (e) => {
    e.preventDefault();
    zoomAt(...localPoint(e), Math.exp(-e.deltaY * (e.deltaMode === 1 ? 0.05 : 0.0015)));
  }, { passive: false });
  map.addEventListener('click', (e) => {
    const id = dragged ? null : hooks.robotAt(...localPoint(e));
    if (id) onSelect(id);
    dragged = false;
  });
  map.addEventListener('pointerleave', () => { $('cursor-pos').textContent = ''; hover(null); });
  $('zoom-in').addEventListener('click', () => zoomCentre(ZOOM_STEP));
  $('zoom-out').addEventListener('click', () => zoomCentre(1 / ZOOM_STEP));
  $('zoom-fit').addEventListener('click', () => fitMap(true));
  // Keep the view's size in step with the layout (the world centre stays put).
  const resize = () => {
    const b = $('map-wrap').getBoundingClientRect();
    if (b.width && b.height) { view.w = b.width; view.h = b.height; requestView(); }
    measureControls(b);
  };
  new ResizeObserver(resize).observe($('map-wrap'));
  for (const q of CONTROLS) for (const e of document.querySelectorAll(q)) new ResizeObserver(resize).observe(e);
  resize();
}

// ---------- the map document: landmarks and places ----------
/** Draws the map document's landmarks: each LED as a dot with a halo, linked, with the id. */
export function showLandmarks(doc) {
  const root = $('landmarks');
  root.textContent = '';
  landmarks = ((doc && doc.landmarks) || []).map((lm) => {
    const g = svgEl('g', { class: 'landmark', 'data-id': lm.id }, root);
    svgEl('title', {}, g).textContent = `${lm.id}: ${lm.leds.map((l) => l.colour).join(', ')}`;
    const link = svgEl('polyline', { class: 'lm-link' }, g);
    const leds = lm.leds.map((led) => ({ led,
      halo: svgEl('circle', { class: 'led-halo', r: 10, fill: ledColour(led.colour) }, g),
      dot: svgEl('circle', { class: 'led', r: 5, fill: ledColour(led.colour), 'data-colour': led.colour }, g) }));
    const text = svgEl('text', { class: 'label lm-label' }, g);
    return { id: lm.id, g, link, leds, label: text, at: null };
  });
  requestView();
}
/** Puts every LED at its overlay position; each landmark's id is anchored under its LEDs. */
function placeLandmarks() {
  for (const m of landmarks) {
    const pts = m.leds.map(({ led, halo, dot }) => {
      const [x, y] = toOverlay(led.x, led.y);
      for (const c of [halo, dot]) { c.setAttribute('cx', x.toFixed(1)); c.setAttribute('cy', y.toFixed(1)); }
      return [x, y];
    });
    m.link.setAttribute('points', pts.map((p) => p.join(',')).join(' '));
    m.at = pts.length ? [pts.reduce((a, p) => a + p[0], 0) / pts.length, Math.max(...pts.map((p) => p[1]))] : null;
  }
}
/** Highlights the landmarks with these ids (the selected robot's landmarks in view). */
export function markInView(ids) {
  const want = new Set(ids || []);
  for (const m of landmarks) m.g.classList.toggle('in-view', want.has(m.id));
}
/** Draws the places with a region as polygons (world) with their names (screen). */
export function showPlaces(list) {
  places = list;
  const regions = $('regions'), labels = $('region-labels');
  regions.textContent = ''; labels.textContent = '';
  for (const p of places.filter(hasRegion)) {
    const h = hue(p.id);
    svgEl('polygon', { class: 'region', 'data-id': p.id, points: p.region.map((q) => q.join(',')).join(' '),
      fill: `hsla(${h}, 70%, 60%, .08)`, stroke: `hsla(${h}, 70%, 65%, .55)` }, regions);
    svgEl('text', { class: 'label region-label', 'data-id': p.id, fill: `hsl(${h}, 75%, 75%)` }, labels).textContent = p.name;
  }
  requestView();
}
/** Outlines a place's region more strongly while a robot is in it. */
export function markOccupied(placeId, occupied) {
  const poly = $('regions').querySelector(`[data-id="${CSS.escape(placeId)}"]`);
  if (poly) poly.dataset.occupied = String(occupied);
}
/** Each region's name, anchored just inside its top edge. */
function regionLabels() {
  return [...$('region-labels').children].flatMap((el) => {
    const p = places.find((q) => q.id === el.dataset.id);
    if (!p) return [];
    const [x, y] = toOverlay(p.region.reduce((a, q) => a + q[0], 0) / p.region.length, Math.max(...p.region.map((q) => q[1])));
    return [{ el, text: p.name, kind: 'fixed', at: [x, y + 18] }];
  });
}
/** The map's own labels for labels.js: places and grid first (`early`), survey notes and
 *  landmark ids (`late`; the ids only from LANDMARK_IDS_MIN_SCALE on). */
export function mapLabels() {
  const lm = view.s >= LANDMARK_IDS_MIN_SCALE ? landmarks.filter((m) => m.at)
    .map((m) => ({ el: m.label, text: m.id, kind: 'below', at: m.at })) : [];
  if (view.s < LANDMARK_IDS_MIN_SCALE) for (const m of landmarks) hideLabel(m.label);
  const survey = surveyLabels.map((l) => ({ el: l.text, text: l.label, kind: 'fixed', at: l.at }));
  return { early: [...regionLabels(), ...gridLabels], late: [...survey, ...lm] };
}


// ---------- a survey's LEDs ----------
/** The 2σ ellipse of a surveyed LED's horizontal covariance `cov_xy_m2` [xx, xy, yy] (m²), or of
 *  its σ x and σ y (`sigma_m`, m) when the result has no covariance. */
function surveyEllipse(led) {
  const c = led.cov_xy_m2, s = led.sigma_m || [];
  if (Array.isArray(c) && c.length === 3 && c.every(num)) return ellipse2SigmaXY(c[0], c[1], c[2]);
  return ellipse2SigmaXY(num(s[0]) ? s[0] * s[0] : 0, 0, num(s[1]) ? s[1] * s[1] : 0);
}
/** A surveyed LED's tooltip: landmark, colour, σ x, y, z and the 2σ semi-axes in mm, sightings. */
function surveyTip(led, e, change) {
  const s = led.sigma_m || [];
  const lines = [`${led.landmark} · ${led.colour}`, `σ x ${mm(s[0])} · y ${mm(s[1])} · z ${mm(s[2])} mm`,
    `2σ ellipse ${mm(e.rx)} × ${mm(e.ry)} mm`, `${led.sightings ?? '—'} sightings`];
  if (change && change.change !== 'unchanged') lines.push(label(change.change));
  return lines.join('\n');
}
/**
 * Draws a survey result's LEDs (null: removes them): each at its surveyed position with its 2σ
 * ellipse at true scale (#survey-ellipses, world: millimetres, seen when zoomed in) and a marker
 * of fixed screen size (#survey-marks) with a tooltip; the LEDs of landmarks the survey added or
 * moved are ringed and their landmark labelled. Test hooks on each ellipse (`.survey-led`):
 * data-landmark, data-colour, data-x, data-y, data-rx, data-ry (m, full precision).
 */
export function showSurvey(result) {
  const world = $('survey-ellipses'), overlay = $('survey-marks');
  world.textContent = ''; overlay.textContent = '';
  surveyMarks = []; surveyLabels = [];
  if (!result) return;
  const changes = new Map((result.changes || []).map((c) => [c.landmark, c]));
  for (const led of result.leds || []) {
    if (!num(led.x) || !num(led.y)) continue;
    const change = changes.get(led.landmark), kind = (change && change.change) || 'unchanged';
    const colour = ledColour(led.colour), e = surveyEllipse(led), tip = surveyTip(led, e, change);
    const el = svgEl('ellipse', { class: 'survey-led', cx: led.x, cy: led.y, rx: e.rx, ry: e.ry,
      transform: `rotate(${deg(e.angle)} ${led.x} ${led.y})`, fill: colour, stroke: colour,
      'data-landmark': led.landmark, 'data-colour': led.colour, 'data-change': kind,
      'data-x': String(led.x), 'data-y': String(led.y), 'data-rx': String(e.rx), 'data-ry': String(e.ry) }, world);
    svgEl('title', {}, el).textContent = tip;
    const changed = kind === 'added' || kind === 'moved';
    const g = svgEl('g', { class: changed ? 'survey-mark changed' : 'survey-mark',
      'data-landmark': led.landmark, 'data-change': kind }, overlay);
    svgEl('title', {}, g).textContent = tip;
    if (changed) svgEl('circle', { class: 'sv-flag', r: SURVEY_FLAG_R }, g);
    svgEl('circle', { class: 'sv-ring', r: SURVEY_MARK_R, stroke: colour }, g);
    svgEl('circle', { class: 'sv-dot', r: 1.8, fill: colour }, g);
    surveyMarks.push({ led, g });
  }
  for (const [id, c] of changes) {
    const leds = surveyMarks.filter((m) => m.led.landmark === id).map((m) => m.led);
    if ((c.change !== 'added' && c.change !== 'moved') || !leds.length) continue;
    const text = svgEl('text', { class: 'label sv-label', 'data-change': c.change }, overlay);
    const cm = num(c.moved_m) ? (c.moved_m * 100).toFixed(1) : '—';
    const words = c.change === 'added' ? `${id} · new` : `${id} · moved ${cm} cm`;
    surveyLabels.push({ text, label: words, leds, at: null });
  }
  placeSurvey();
  requestView();
}
/** Puts each survey LED's marker at its overlay position, and anchors each label above its
 *  landmark's LEDs (the map's own landmark label is below them). */
function placeSurvey() {
  for (const { led, g } of surveyMarks) {
    const [x, y] = toOverlay(led.x, led.y);
    g.setAttribute('transform', `translate(${x.toFixed(1)} ${y.toFixed(1)})`);
  }
  for (const l of surveyLabels) {
    const pts = l.leds.map((q) => toOverlay(q.x, q.y));
    l.at = [pts.reduce((a, p) => a + p[0], 0) / pts.length, Math.min(...pts.map((p) => p[1])) - SURVEY_FLAG_R - 6];
  }
}
