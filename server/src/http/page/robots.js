// Asterism live map · the robots on the map as data for canvas.js (which paints their markers,
// 2σ ellipses and trails) and their labels for labels.js. app.js calls drawRobot once per
// animation frame for the robots that changed. A robot's `gfx` is { at: [x, y] overlay px,
// hidden (filtered out), selected, status, conn, theta (rad), ellipse: { rx, ry, angle } m and
// rad or null, label: its <text>, text, trailEnd: canvas.js's }; the label element is in the
// document only while shown.
import { num, hasPose, ellipse2Sigma, connOf, connLabel } from './api.js';
import { toOverlay } from './view.js';
import { hideLabel } from './labels.js';
import { statusOf } from './fleet.js';
import { invalidate, invalidateTrails } from './canvas.js';

const SVGNS = 'http://www.w3.org/2000/svg';
const drawn = new Map();   // robot id → the record of each robot with a pose on the map
const $ = (id) => document.getElementById(id);
/** Sets attribute `k` of element `e` unless it already has value `v`. */
function put(e, k, v) { if (e.getAttribute(k) !== v) e.setAttribute(k, v); }

/** A robot's drawing state; its label waits outside the document until labels.js shows it. */
function createRobot(r) {
  const label = document.createElementNS(SVGNS, 'text');
  label.setAttribute('class', 'label r-label');
  label.setAttribute('data-id', r.id);
  label.__home = $('robot-labels');
  r.gfx = { at: null, hidden: false, selected: false, status: null, conn: null, theta: 0, ellipse: null,
    label, text: '', trailEnd: null };
  drawn.set(r.id, r);
}
/** Removes a robot from the map (no pose, or gone from the map). */
export function removeRobot(r) {
  if (!r.gfx) return;
  r.gfx.label.remove();
  r.gfx = null;
  drawn.delete(r.id);
  invalidateTrails();
}
/** The label's text: the id, and the connection unless online. */
function labelText(r) {
  const c = connOf(r);
  return c === 'online' ? r.id : `${r.id} · ${connLabel(c)}`;
}
/** Draws a robot (in the next paint): marker, ellipse and trail; none of it when `hidden`
 *  (filtered out). `trail`: the trail changed (the canvas repaints every trail anyway). */
export function drawRobot(r, { selected, hidden }) {
  if (!hasPose(r.pose)) { removeRobot(r); return; }
  if (!r.gfx) createRobot(r);
  const g = r.gfx, p = r.pose;
  if (hidden && !g.hidden) hideLabel(g.label);
  if (hidden !== g.hidden || selected !== g.selected) invalidateTrails();
  g.hidden = hidden; g.selected = selected;
  g.status = statusOf(r); g.conn = connOf(r);
  g.theta = num(p.theta) ? p.theta : 0;
  g.ellipse = Array.isArray(p.covariance) ? ellipse2Sigma(p.covariance) : null;
  g.at = toOverlay(p.x, p.y);
  g.text = labelText(r);
  put(g.label, 'data-status', g.status); put(g.label, 'data-connection', g.conn);
  if (g.label.classList.contains('selected') !== selected) g.label.classList.toggle('selected', selected);
  invalidate();
}
/** A robot's trail changed (points aged out): repaint. */
export function drawTrail(r) { if (r.gfx) invalidate(); }
/** Every label's anchor again (after the zoom changed). */
export function repositionRobots() {
  for (const r of drawn.values()) r.gfx.at = toOverlay(r.pose.x, r.pose.y);
  invalidate();
}

const SEVERITY = { lost: 0, dead_reckoning: 1, uninitialized: 2, tracking: 3 };
/**
 * The robots' labels for labels.js: [the selected and the hovered robot's (always shown), the
 * others' by status (lost first) and in the order `order` gives them].
 */
export function robotLabels(order, selected, hovered) {
  const first = [], rest = [[], [], [], []];
  for (const r of order) {
    if (!r.gfx) continue;
    if (r.gfx.hidden && r.id !== selected) continue;
    const it = { el: r.gfx.label, text: r.gfx.text, kind: 'robot', at: r.gfx.at, must: false };
    if (r.id === selected || r.id === hovered) { it.must = true; first.push(it); } else rest[SEVERITY[statusOf(r)] ?? 3].push(it);
  }
  return [first, [].concat(...rest)];
}
