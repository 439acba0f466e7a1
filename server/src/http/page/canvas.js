// Asterism live map · the robots painted on two <canvas> under the SVG map: the trails' kept
// points on one (#trail-canvas), repainted at most every TRAIL_REPAINT_MS unless the view, the
// filter or the selection changed; and on the other (#robot-canvas) each trail's newest part,
// from the last point the trail canvas has to the robot, its 2σ ellipse and its marker, at most
// once per animation frame and only when a robot or the view changed. Both follow the screen's
// devicePixelRatio; robots of one look are batched into one path, so a frame costs a few fills
// and strokes whatever the fleet's size, and the document holds no element per robot. Ellipses
// smaller than the marker and markers off the map are not drawn. Clicks and hovers are hit-tested
// against the markers' positions; the robots painted are exposed to tests and benches through
// `data-drawn` on the canvas (how many) and `window.asterismMap.drawn()` (which, where).
// World units are metres (x right, y up); screen units are CSS pixels from the map's top-left.
import { hasPose } from './api.js';
import { viewNow } from './view.js';
import { requestFrame } from './frame.js';

const HULL = [[13, 0], [-8, -9], [-4, 0], [-8, 9]];   // px: the marker, pointing along +x
const HIT_R = 20;         // px: a click or hover this close to a marker's centre is on it
const RING_R = 17;        // px: the selected robot's ring
const MIN_ELLIPSE_PX = 3.5; // px: a 2σ ellipse this small lies under the marker: not drawn
const CULL_PX = 24;       // px beyond the map's edges where markers and ellipses are still drawn
const TRAIL_REPAINT_MS = 500;   // least time between two paints of the trail canvas, same view
const TAIL_SEARCH = 16;   // trail points searched, from the newest, for the trail canvas's last
const STATUS_VAR = { tracking: '--ok', dead_reckoning: '--warn', lost: '--bad' };

let canvas = null, ctx = null, colour = null;   // the robot canvas, its context, the palette (CSS)
let trailCanvas = null, trailCtx = null;        // the trail canvas and its context
let stale = true;         // a robot changed since the last paint
let trailsStale = true;   // a robot changed since the trail canvas's last paint
let trailsNow = true;     // ... in a way that repaints it in the next frame (filter, selection)
let trailsAt = 0;         // when the trail canvas was last painted (performance.now, ms)
let trailsView = '';      // the view (and pixel ratio) of that paint
let trailTimer = null;    // a frame asked for when the trail canvas's repaint is due
let paintedView = '';     // the view (and pixel ratio) of the last paint
let shown = [];           // the robot records of the last paint, in paint order (selected last)
let drawnCount = -1;      // the count last written to data-drawn

/** Asks for a paint in the next frame (a robot's pose, look, trail or visibility changed). */
export function invalidate() { stale = true; trailsStale = true; requestFrame(); }
/** Repaints the trails too in the next frame (a robot was hidden, shown, selected or removed). */
export function invalidateTrails() { trailsNow = true; invalidate(); }

/** The palette from the style sheet's custom properties (grey while it has none), read once. */
function palette() {
  const css = getComputedStyle(document.documentElement), v = (k) => css.getPropertyValue(k).trim() || '#94a3b8';
  const status = {};
  for (const s in STATUS_VAR) status[s] = v(STATUS_VAR[s]);
  return { status, idle: v('--idle'), grey: v('--grey'), accent: v('--accent'), bg: v('--bg') };
}
/** Canvas `el`'s context, sized to the view in device pixels, cleared, in CSS pixels. */
function clear(el, c, v) {
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(v.w * dpr)), h = Math.max(1, Math.round(v.h * dpr));
  if (el.width !== w || el.height !== h) { el.width = w; el.height = h; }
  c.setTransform(dpr, 0, 0, dpr, 0, 0);
  c.clearRect(0, 0, v.w, v.h);
  return c;
}
function init() {
  if (canvas) return;
  canvas = document.getElementById('robot-canvas');
  ctx = canvas.getContext('2d');
  trailCanvas = document.getElementById('trail-canvas');
  trailCtx = trailCanvas.getContext('2d');
  colour = palette();
}
/** World (x, y) m to screen px under view `v`. */
const sx = (v, x) => v.w / 2 + (x - v.cx) * v.s;
const sy = (v, y) => v.h / 2 - (y - v.cy) * v.s;
const offline = (g) => g.conn === 'offline' || g.conn === 'connection_broken';
const statusColour = (g) => colour.status[g.status] || colour.idle;

/**
 * Paints the robots of `order` (the page's natural order) that are drawn and not filtered out,
 * the selected one (id `selected`) last, when anything changed since the last paint.
 */
export function paintRobots(order, selected) {
  const v = viewNow(), key = `${v.s} ${v.cx} ${v.cy} ${v.w} ${v.h} ${window.devicePixelRatio}`;
  if (!stale && key === paintedView) return;
  stale = false; paintedView = key;
  init();
  let top = null;
  shown = [];
  for (const r of order) {
    if (!r.gfx || r.gfx.hidden || !hasPose(r.pose)) continue;
    if (r.id === selected) top = r; else shown.push(r);
  }
  if (top) shown.push(top);
  paintTrails(v, key, top);
  const c = clear(canvas, ctx, v);
  strokeTails(c, v, top);
  drawEllipses(c, v, top);
  drawMarkers(c, v, top);
  c.globalAlpha = 1; c.setLineDash([]);
  if (drawnCount !== shown.length) { drawnCount = shown.length; canvas.dataset.drawn = String(drawnCount); }
}
/** The trail canvas, when its repaint is due (or a frame asked for when it will be). */
function paintTrails(v, key, top) {
  const now = performance.now(), due = trailsNow || key !== trailsView
    || (trailsStale && now - trailsAt >= TRAIL_REPAINT_MS);
  if (!due) {
    if (trailsStale && !trailTimer) {
      trailTimer = setTimeout(() => { trailTimer = null; stale = true; requestFrame(); },
        TRAIL_REPAINT_MS - (now - trailsAt));
    }
    return;
  }
  trailsNow = false; trailsStale = false; trailsAt = now; trailsView = key;
  const c = clear(trailCanvas, trailCtx, v);
  strokeTrails(c, v, top, (c2, r) => {
    const t = r.trail;
    r.gfx.trailEnd = t.length ? t[t.length - 1] : null;
    if (!t.length) return;
    c2.moveTo(sx(v, t[0][0]), sy(v, t[0][1]));
    for (let i = 1; i < t.length; i++) c2.lineTo(sx(v, t[i][0]), sy(v, t[i][1]));
  });
}
/** Groups the robots of the last paint but `top` by `key(gfx)`: Map key → [records]. */
function groupBy(top, key) {
  const groups = new Map();
  for (const r of shown) {
    if (r === top) continue;
    const k = key(r.gfx), list = groups.get(k);
    if (list) list.push(r); else groups.set(k, [r]);
  }
  return groups;
}
/** Adds the newest part of robot `r`'s trail to the current path: from the last point the trail
 *  canvas has (or the first kept point, when it has none of them) to the robot. */
function traceTail(c, v, r) {
  const t = r.trail, end = r.gfx.trailEnd;
  let i = t.length - 1;
  while (i >= 0 && i >= t.length - TAIL_SEARCH && t[i] !== end) i--;
  if (end && t[i] !== end) trailsNow = true;   // a new trail (seeded): the trail canvas again
  if (i < 0 || t[i] !== end) i = end ? t.length - 1 : 0;
  const from = t[i] || [r.pose.x, r.pose.y];
  c.moveTo(sx(v, from[0]), sy(v, from[1]));
  for (let k = i + 1; k < t.length; k++) c.lineTo(sx(v, t[k][0]), sy(v, t[k][1]));
  c.lineTo(sx(v, r.pose.x), sy(v, r.pose.y));
}
/** Strokes a part of every trail, `trace(c, r)` adding robot r's to the path: one stroke per
 *  colour and dash; the selected robot's brighter, on top. */
function strokeTrails(c, v, top, trace) {
  c.lineWidth = 2; c.lineJoin = 'round'; c.lineCap = 'round'; c.globalAlpha = 0.45;
  for (const [k, list] of groupBy(top, (g) => `${statusColour(g)}|${offline(g)}`)) {
    const [stroke, dashed] = k.split('|');
    c.beginPath();
    for (const r of list) trace(c, r);
    c.strokeStyle = stroke; c.setLineDash(dashed === 'true' ? [4, 4] : []);
    c.stroke();
  }
  if (!top) return;
  c.beginPath(); trace(c, top);
  c.strokeStyle = colour.accent; c.globalAlpha = 0.9; c.lineWidth = 2.5;
  c.setLineDash(offline(top.gfx) ? [4, 4] : []);
  c.stroke();
  c.globalAlpha = 1; c.setLineDash([]);
}
/** The trails' newest parts, on the robot canvas. */
const strokeTails = (c, v, top) => strokeTrails(c, v, top, (c2, r) => traceTail(c2, v, r));
/** Whether screen point (x, y) px is on the map or within CULL_PX of it. */
const onMap = (v, x, y) => x > -CULL_PX && y > -CULL_PX && x < v.w + CULL_PX && y < v.h + CULL_PX;
/** Adds robot `r`'s 2σ ellipse to the current path; false when it is too small to see. */
function traceEllipse(c, v, r) {
  const e = r.gfx.ellipse;
  if (!e) return false;
  const rx = e.rx * v.s, ry = e.ry * v.s, rot = -e.angle, x = sx(v, r.pose.x), y = sy(v, r.pose.y);
  if (!(rx >= MIN_ELLIPSE_PX) || (rx < v.w && !onMap(v, x, y))) return false;
  c.moveTo(x + rx * Math.cos(rot), y + rx * Math.sin(rot));
  c.ellipse(x, y, rx, Math.max(ry, 0), rot, 0, 2 * Math.PI);
  return true;
}
/** The 2σ ellipses (screen y points down, so a world angle turns the other way). */
function drawEllipses(c, v, top) {
  c.lineWidth = 1.3;
  const paint = (stroke, dashed, width) => {
    c.fillStyle = stroke; c.globalAlpha = 0.14; c.fill();
    c.strokeStyle = stroke; c.globalAlpha = 0.85; c.lineWidth = width;
    c.setLineDash(dashed ? [4, 3] : []); c.stroke();
  };
  for (const [k, list] of groupBy(top, (g) => `${statusColour(g)}|${offline(g)}`)) {
    const [stroke, dashed] = k.split('|');
    c.beginPath();
    let any = false;
    for (const r of list) any = traceEllipse(c, v, r) || any;
    if (any) paint(stroke, dashed === 'true', 1.3);
  }
  if (top) { c.beginPath(); if (traceEllipse(c, v, top)) paint(statusColour(top.gfx), offline(top.gfx), 2); }
}
/** Adds robot `r`'s marker, turned to its heading, to the current path. */
function traceMarker(c, v, r) {
  const x = sx(v, r.pose.x), y = sy(v, r.pose.y), a = -r.gfx.theta, cos = Math.cos(a), sin = Math.sin(a);
  if (!onMap(v, x, y)) return;
  HULL.forEach(([hx, hy], i) => {
    const px = x + hx * cos - hy * sin, py = y + hx * sin + hy * cos;
    if (i) c.lineTo(px, py); else c.moveTo(px, py);
  });
  c.closePath();
}
/** The markers: online ones filled with their status colour; offline ones grey, dashed in it,
 *  fainter; the selected one last, ringed. */
function drawMarkers(c, v, top) {
  c.lineJoin = 'round';
  const paint = (g) => {
    const off = offline(g);
    c.globalAlpha = off ? 0.8 : 1;
    c.fillStyle = off ? colour.grey : statusColour(g); c.fill();
    c.strokeStyle = off ? statusColour(g) : colour.bg; c.lineWidth = off ? 1.8 : 1.5;
    c.setLineDash(off ? [3, 2] : []); c.stroke();
  };
  for (const list of groupBy(top, (g) => `${statusColour(g)}|${offline(g)}`).values()) {
    c.beginPath();
    for (const r of list) traceMarker(c, v, r);
    paint(list[0].gfx);
  }
  if (!top) return;
  c.beginPath(); traceMarker(c, v, top); paint(top.gfx);
  c.beginPath(); c.arc(sx(v, top.pose.x), sy(v, top.pose.y), RING_R, 0, 2 * Math.PI);
  c.globalAlpha = 1; c.setLineDash([]); c.strokeStyle = colour.accent; c.lineWidth = 2; c.stroke();
}

/** The id of the robot whose marker is nearest screen point (px, py), within HIT_R; or null. */
export function robotAt(px, py) {
  const v = viewNow();
  let best = null, bestD = HIT_R;
  for (let i = shown.length - 1; i >= 0; i--) {   // the top one (the selected) wins a tie
    const r = shown[i];
    if (!hasPose(r.pose)) continue;
    const d = Math.hypot(sx(v, r.pose.x) - px, sy(v, r.pose.y) - py);
    if (d < bestD) { best = r.id; bestD = d; }
  }
  return best;
}
/**
 * The test and benchmark hook: the robots painted last, in the page's natural order (the selected
 * one last): [{ id, x, y (m, its pose), px, py (CSS px from the canvas's top-left) }].
 */
function drawn() {
  const v = viewNow();
  return shown.filter((r) => hasPose(r.pose))
    .map((r) => ({ id: r.id, x: r.pose.x, y: r.pose.y, px: sx(v, r.pose.x), py: sy(v, r.pose.y) }));
}
window.asterismMap = Object.freeze({ drawn });
