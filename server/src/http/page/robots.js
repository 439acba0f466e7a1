// Asterism live map · the robots on the map: each one's marker (overlay), 2σ ellipse and trail
// (world), tooltip and label. app.js calls drawRobot once per animation frame for the robots
// that changed; every write is skipped when the value is the one already there.
import { num, hasPose, ellipse2Sigma, connOf, connLabel, label } from './api.js';
import { svgEl, toOverlay, deg, f3 } from './view.js';
import { hideLabel } from './labels.js';
import { statusOf } from './fleet.js';

const drawn = new Map();   // robot id → the record of each robot with a marker
const $ = (id) => document.getElementById(id);
/** Sets attribute `k` of element `e` unless it already has value `v`. */
function put(e, k, v) { if (e.getAttribute(k) !== v) e.setAttribute(k, v); }

/** The robot's SVG: trail and ellipse (world), marker with ring and hull, label (overlay). */
function createRobot(r) {
  const g = svgEl('g', { class: 'robot', 'data-id': r.id }, $('robots'));
  const title = svgEl('title', {}, g);
  svgEl('circle', { class: 'hit', r: 20 }, g);
  svgEl('circle', { class: 'ring', r: 17 }, g);
  const body = svgEl('g', {}, g);
  svgEl('path', { class: 'hull', d: 'M13,0 L-8,-9 L-4,0 L-8,9 Z' }, body);
  r.gfx = { g, body, title, at: null, hidden: false,
    trail: svgEl('polyline', { class: 'trail', 'data-id': r.id }, $('trails')),
    ellipse: svgEl('ellipse', { class: 'cov', 'data-id': r.id }, $('ellipses')),
    label: svgEl('text', { class: 'label r-label', 'data-id': r.id }, $('robot-labels')) };
  drawn.set(r.id, r);
}
/** Removes a robot's SVG (no pose, or gone from the map). */
export function removeRobot(r) {
  if (!r.gfx) return;
  for (const k of ['g', 'trail', 'ellipse', 'label']) r.gfx[k].remove();
  r.gfx = null;
  drawn.delete(r.id);
}
/** Shows or hides (filtered out) a robot's marker, ellipse, trail and label. */
function setHidden(r, hidden) {
  if (r.gfx.hidden === hidden) return;
  r.gfx.hidden = hidden;
  for (const k of ['g', 'trail', 'ellipse', 'label']) r.gfx[k].toggleAttribute('hidden', hidden);
  if (hidden) hideLabel(r.gfx.label);
}
/** The label's text: the id, and the connection unless online. */
function labelText(r) {
  const c = connOf(r);
  return c === 'online' ? r.id : `${r.id} · ${connLabel(c)}`;
}
/**
 * Draws a robot: marker, ellipse and, with `trail`, its trail; hidden when filtered out. Test
 * hooks: data-x/data-y (m), data-status and data-connection on the marker.
 */
export function drawRobot(r, { selected, hidden, trail }) {
  if (!hasPose(r.pose)) { removeRobot(r); return; }
  const fresh = !r.gfx;
  if (fresh) createRobot(r);
  setHidden(r, hidden);
  const p = r.pose, status = statusOf(r), conn = connOf(r), { g, ellipse, label: text } = r.gfx;
  for (const e of [g, ellipse, r.gfx.trail, text]) {
    put(e, 'data-status', status); put(e, 'data-connection', conn);
    if (e.classList.contains('selected') !== selected) e.classList.toggle('selected', selected);
  }
  put(g, 'data-x', f3(p.x)); put(g, 'data-y', f3(p.y));
  const tip = `${r.name} (${r.id}) · ${label(status)} · ${connLabel(conn)}`;
  if (r.gfx.title.textContent !== tip) r.gfx.title.textContent = tip;
  r.gfx.text = labelText(r);
  positionRobot(r);
  if (Array.isArray(p.covariance)) {
    const e = ellipse2Sigma(p.covariance), a = deg(e.angle).toFixed(1);
    const at = { cx: f3(p.x), cy: f3(p.y), rx: f3(e.rx), ry: f3(e.ry), transform: `rotate(${a} ${f3(p.x)} ${f3(p.y)})` };
    for (const k in at) ellipse.setAttribute(k, at[k]);
  }
  if (trail || fresh) drawTrail(r);
  if (selected && g.nextSibling) g.parentNode.appendChild(g);   // the selected robot on top
}
/** The trail polyline: the kept points [x, y, ms], then the current position. */
export function drawTrail(r) {
  if (!r.gfx) return;
  const pts = r.trail.map((q) => `${f3(q[0])},${f3(q[1])}`);
  r.gfx.trail.setAttribute('points', pts.concat(`${f3(r.pose.x)},${f3(r.pose.y)}`).join(' '));
}
/** The marker at the robot's overlay position, turned to its heading (screen y points down). */
function positionRobot(r) {
  const [x, y] = toOverlay(r.pose.x, r.pose.y), theta = num(r.pose.theta) ? r.pose.theta : 0;
  r.gfx.at = [x, y];
  put(r.gfx.g, 'transform', `translate(${x.toFixed(1)} ${y.toFixed(1)})`);
  put(r.gfx.body, 'transform', `rotate(${(-deg(theta)).toFixed(1)})`);
}
/** Every marker again (after the zoom changed). */
export function repositionRobots() { for (const r of drawn.values()) positionRobot(r); }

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
