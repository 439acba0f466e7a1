// Asterism live map · the side panel: the robot list (natural order, filtered), the selected
// robot's details and the places with the robots in them. Rendered from the page's state (see
// app.js) at most every RENDER_MS, and every second for the ages; list items are built once and
// written only where their text changed.
import { num, hasPose, hasRegion, ellipse2Sigma, connOf, connLabel, label, sessionOf } from './api.js';
import { deg, f3, hue, markOccupied } from './view.js';
import { matches, placeOf as placeIn, statusOf } from './fleet.js';
import { renderSummary } from './filters.js';

const RENDER_MS = 250;   // least time between two renders for stream updates
let model = null;        // the page's state: { robots, order, selected, follow, filter, places }
let actions = { select: () => {}, follow: () => {} };   // select(id or null), follow(on)
let timer = null;        // a pending render
let listed = [];         // the list items in the order last shown

// ---------- helpers ----------
const $ = (id) => document.getElementById(id);
/** An HTML element with a class and text, appended to `parent` when given. */
function htmlEl(tag, cls, text, parent) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (text != null) e.textContent = text;
  return parent ? parent.appendChild(e) : e;
}
/** A length in metres as mm, cm or m. */
const fmtLen = (m) => (!num(m) ? '—' : Math.abs(m) < 0.01 ? `${(m * 1000).toFixed(1)} mm`
  : Math.abs(m) < 1 ? `${(m * 100).toFixed(1)} cm` : `${m.toFixed(2)} m`);
/** A duration in seconds, short. */
const fmtAge = (s) => (!num(s) ? '—' : s < 10 ? `${s.toFixed(1)} s` : s < 120 ? `${Math.round(s)} s`
  : s < 7200 ? `${Math.round(s / 60)} min` : `${Math.round(s / 3600)} h`);
/** An RFC 3339 time as local clock time with its age. */
function fmtTime(iso) {
  const t = Date.parse(iso);
  if (!iso || isNaN(t)) return '—';
  return `${new Date(t).toLocaleTimeString()} (${fmtAge(Math.max(0, (Date.now() - t) / 1000))} ago)`;
}
const plural = (n, word) => `${n} ${word}${n === 1 ? '' : 's'}`;

/** The robot's place: the recognized one, else the region its pose lies in, else null. */
const placeOf = (r) => placeIn(r, model.places);
/** When the server last heard from the robot: its `last_seen`, or a later pose while online. */
function lastSeen(r) {
  const seen = Date.parse(r.connection && r.connection.last_seen) || 0;
  const t = Math.max(seen, connOf(r) === 'online' ? r.poseAt : 0);
  return t ? new Date(t).toISOString() : null;
}

// ---------- rendering ----------
/** Wires the panel to the page's state; `on`: { select(id or null), follow(on) }. */
export function initPanel(state, on) {
  model = state;
  actions = on;
  $('details-close').addEventListener('click', () => on.select(null));
  $('details-follow').addEventListener('click', () => on.follow(!model.follow));
}
/** Renders soon, once for any number of calls within RENDER_MS. */
export function schedulePanel() {
  if (!timer) timer = setTimeout(() => { timer = null; renderPanel(); }, RENDER_MS);
}
export function renderPanel() {
  clearTimeout(timer); timer = null;
  renderSummary(); renderRobotList(); renderDetails(); renderPlaceList();
}

/** Sets `el`'s text unless it is already that. */
function text(el, t) { if (el.textContent !== t) el.textContent = t; }
/** The robots that pass the filter, in natural order, one item each: built once, written where
 *  changed, moved only when the order changed (no flicker, focus and scroll kept). */
function renderRobotList() {
  const all = model.order, shown = all.filter((r) => matches(r, model.filter, model.places));
  text($('robot-count'), all.length ? (shown.length === all.length ? `${all.length}` : `${shown.length} of ${all.length}`) : '');
  $('robot-empty').hidden = shown.length > 0;
  $('robot-empty').textContent = all.length ? 'No robot matches the filter.' : 'No robots on this map.';
  const items = shown.map((r) => r.item || (r.item = robotItem(r)));
  if (items.length !== listed.length || items.some((it, k) => it !== listed[k])) {
    $('robot-list').replaceChildren(...items.map((it) => it.li));
    listed = items;
  }
  for (const r of shown) fillItem(r);
}
/** Writes a list item's name, badges and line under it where they changed. */
function fillItem(r) {
  const { li, name, status, conn: connEl, sub, last } = r.item;
  const p = r.pose || {}, st = statusOf(r), conn = connOf(r), place = placeOf(r);
  const line = `${r.id} · ${hasPose(p) ? (place ? place.name : 'no place') : 'no pose yet'}`;
  const key = `${r.name}\n${st}\n${conn}\n${line}\n${model.selected === r.id}`;
  if (key === last.key) return;
  last.key = key;
  Object.assign(li.dataset, { id: r.id, status: st, connection: conn });
  li.classList.toggle('selected', model.selected === r.id);
  text(name, r.name);
  text(status, st === 'uninitialized' ? 'no pose' : label(st));
  connEl.className = `badge ri-conn conn-${conn}`;
  text(connEl, connLabel(conn));
  text(sub, line);
}
/** A robot's list item from the #robot-item template. */
function robotItem(r) {
  const li = $('robot-item').content.firstElementChild.cloneNode(true);
  li.querySelector('button').addEventListener('click', () => actions.select(r.id));
  const [name, status, conn, sub] = ['.ri-name', '.ri-status', '.ri-conn', '.ri-sub'].map((q) => li.querySelector(q));
  return { li, name, status, conn, sub, last: { key: null } };
}
/** Removes a robot's list item (the robot left the map). */
export function removeItem(r) {
  if (!r.item) return;
  r.item.li.remove();
  listed = listed.filter((it) => it !== r.item);
  r.item = null;
}

/** Standard deviation i of the covariance's diagonal (0: x, 4: y in m; 8: θ in rad). */
const sigma = (p, i) => Math.sqrt(p.covariance[i]);
/** "2 · scl-a, scl-b", "none", or null when the server does not say. */
function inViewText(ids) {
  if (!Array.isArray(ids)) return null;
  return ids.length ? `${ids.length} · ${ids.join(', ')}` : 'none';
}
/** The details values by `data-k` (see index.html); null shows as "not reported by the API". */
const DETAILS = {
  name: (r) => r.name,
  id: (r) => r.id,
  status: (r, p) => label(p.status),
  connection: (r) => connLabel(connOf(r)),
  position: (r, p) => (hasPose(p) ? `${f3(p.x)}, ${f3(p.y)} m` : 'no pose yet'),
  theta: (r, p) => (num(p.theta) ? `${deg(p.theta).toFixed(1)}°` : '—'),
  sigma_xy: (r, p) => (p.covariance ? `${fmtLen(sigma(p, 0))} · ${fmtLen(sigma(p, 4))}` : '—'),
  sigma_theta: (r, p) => (p.covariance ? `${deg(sigma(p, 8)).toFixed(2)}°` : '—'),
  ellipse: (r, p) => {
    if (!p.covariance) return '—';
    const e = ellipse2Sigma(p.covariance);
    return `${fmtLen(e.rx)} × ${fmtLen(e.ry)}`;
  },
  score: (r, p) => (p.agv_position && p.agv_position.positionInitialized ? p.agv_position.localizationScore.toFixed(2) : '—'),
  fix_age: (r, p) => (num(p.last_fix_age_s) ? `${fmtAge(p.last_fix_age_s + (Date.now() - r.poseAt) / 1000)} ago` : 'none yet'),
  landmarks: (r, p) => inViewText(p.landmarks_in_view),
  seq: (r, p) => (num(p.seq) ? (p.seq ? `#${p.seq}` : 'none yet') : null),
  stamp: (r, p) => fmtTime(p.stamp),
  place: (r) => { const pl = placeOf(r); return pl ? `${pl.name} (${pl.how})` : 'unknown'; },
  recognition: (r, p) => (p.place ? `${label(p.place.status)}${num(p.place.score) ? `, score ${p.place.score.toFixed(2)}` : ''}` : 'no visual words yet'),
  last_seen: (r) => fmtTime(lastSeen(r)),
  edge_version: (r) => (r.connection && r.connection.edge_version) || '—',
  session: (r) => sessionOf(r) || '—',
  map: (r) => r.map_id,
};
/** The selected robot's details, or the hint to select one. */
export function renderDetails() {
  const r = model.robots.get(model.selected), body = $('details-body');
  $('details-empty').hidden = !!r;
  body.hidden = !r;
  if (!r) return;
  const follow = $('details-follow');
  follow.setAttribute('aria-pressed', String(model.follow));
  follow.textContent = model.follow ? 'Following' : 'Follow';
  const p = r.pose || {};
  $('details-badges').dataset.status = p.status || 'uninitialized';
  body.querySelector('[data-k="connection"]').className = `badge conn-${connOf(r)}`;
  for (const dd of body.querySelectorAll('[data-k]')) {
    const fill = DETAILS[dd.dataset.k];
    const v = fill ? fill(r, p) : null;
    dd.textContent = v == null ? 'not reported by the API' : v;
    dd.classList.toggle('na', v == null);
  }
}

/** Every place with the robots in it; occupied regions are outlined more strongly. */
function renderPlaceList() {
  const list = $('place-list'), places = model.places;
  list.textContent = '';
  $('place-count').textContent = places.length || '';
  $('place-empty').hidden = places.length > 0;
  const robots = model.order.map((r) => [r, placeOf(r)]);
  for (const pl of places) {
    const inside = robots.filter(([, p]) => p && p.id === pl.id).map(([r]) => r.id);
    const li = htmlEl('li', 'place-item', null, list);
    li.style.setProperty('--c', `hsl(${hue(pl.id)}, 70%, 62%)`);
    htmlEl('span', 'swatch', null, li);
    const text = htmlEl('div', '', null, li);
    htmlEl('div', 'p-name', pl.name, text);
    const meta = `${pl.id} · ${hasRegion(pl) ? 'region' : 'no region'} · ${plural((pl.landmarks || []).length, 'landmark')}`;
    htmlEl('div', 'p-meta', meta, text);
    const who = htmlEl('div', 'p-robots', inside.length > 2 ? `${inside.length} robots` : inside.join(', ') || '—', li);
    who.title = inside.join(', ');
    markOccupied(pl.id, inside.length > 0);
  }
}
