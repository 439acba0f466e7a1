// Asterism live map · the fleet as data, no DOM: natural order, the filters, the summary counts,
// each robot's place, and the budgets that scale with the number of robots (stream rate, trail
// length). app.js, panel.js, filters.js and the map use these.
import { hasPose, hasRegion, connOf } from './api.js';

/** Statuses and connections in the order the summary shows them; `uninitialized` is "no pose". */
export const STATUSES = ['tracking', 'dead_reckoning', 'lost', 'uninitialized'];
export const CONNECTIONS = ['online', 'connection_broken', 'offline'];
/** What the page asks of the stream at most, all robots together: pose events per second. */
const EVENT_BUDGET_PER_S = 1000;
const STREAM_HZ_LEVELS = [10, 5, 3, 2, 1];   // per robot, the highest that fits the budget
/** Trail points kept, all robots together, and the bounds per robot; points added per second,
 *  all robots together, and the least time between two points of one robot (ms). */
const TRAIL_BUDGET = 30000, TRAIL_MIN = 30, TRAIL_MAX = 300, TRAIL_POINTS_PER_S = 500, TRAIL_STEP_MS = 200;

/** Natural order: "robot 2" before "robot 10", case and accents aside. */
const collator = new Intl.Collator(undefined, { numeric: true, sensitivity: 'base' });
export const naturalCompare = (a, b) => collator.compare(a, b);
/** Robots by name, then id, in natural order. */
export const byName = (a, b) => naturalCompare(a.name, b.name) || naturalCompare(a.id, b.id);

/** A robot's status; `uninitialized` until it has a pose. */
export const statusOf = (r) => (r.pose && r.pose.status) || 'uninitialized';

/** Pose events per robot per second to ask of the stream for `n` robots. */
export function streamHz(n) {
  return STREAM_HZ_LEVELS.find((hz) => hz * Math.max(n, 1) <= EVENT_BUDGET_PER_S) || 1;
}
/** Least time between two trail points of one robot for `n` robots, ms. */
export const trailStepMs = (n) => Math.max(TRAIL_STEP_MS, 1000 * Math.max(n, 1) / TRAIL_POINTS_PER_S);
/** Trail points to keep per robot for `n` robots. */
export const trailMax = (n) => Math.max(TRAIL_MIN, Math.min(TRAIL_MAX, Math.floor(TRAIL_BUDGET / Math.max(n, 1))));

// ---------- places ----------
/** Whether world point (x, y) lies inside polygon [[x, y]…] (even-odd rule). */
function inPolygon(x, y, poly) {
  let inside = false;
  for (let i = 0, j = poly.length - 1; i < poly.length; j = i++) {
    const [xi, yi] = poly[i], [xj, yj] = poly[j];
    if ((yi > y) !== (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi) inside = !inside;
  }
  return inside;
}
/** The robot's place among `places`: the recognized one, else the region its pose lies in, else null. */
export function placeOf(r, places) {
  const p = r.pose && r.pose.place;
  if (p && p.id) return { id: p.id, name: p.name || p.id, how: 'recognized' };
  if (!hasPose(r.pose)) return null;
  const g = places.find((q) => hasRegion(q) && inPolygon(r.pose.x, r.pose.y, q.region));
  return g ? { id: g.id, name: g.name, how: 'by region' } : null;
}

// ---------- filters ----------
/** No filter: every robot. `place` is a place id, `-` for robots in no place. */
export const NO_FILTER = Object.freeze({ text: '', status: '', connection: '', place: '' });
export const isFiltered = (f) => !!(f.text.trim() || f.status || f.connection || f.place);
/** The search's terms: lower case, split at spaces; every one must be in the id or the name. */
const terms = (text) => text.toLowerCase().split(/\s+/).filter(Boolean);
/** Whether robot `r` passes filter `f` (places: the map's places, for `f.place`). */
export function matches(r, f, places) {
  if (f.status && statusOf(r) !== f.status) return false;
  if (f.connection && connOf(r) !== f.connection) return false;
  if (f.place) {
    const p = placeOf(r, places);
    if (f.place === '-' ? p : !p || p.id !== f.place) return false;
  }
  const want = terms(f.text);
  if (!want.length) return true;
  const hay = `${r.id} ${r.name}`.toLowerCase();
  return want.every((t) => hay.includes(t));
}

// ---------- summary ----------
/** Robots per status and per connection: { status: { tracking: n, … }, connection: { … }, total }. */
export function summarize(robots) {
  const s = { status: {}, connection: {}, total: 0 };
  for (const k of STATUSES) s.status[k] = 0;
  for (const k of CONNECTIONS) s.connection[k] = 0;
  for (const r of robots) {
    s.total++;
    const st = statusOf(r), c = connOf(r);
    s.status[st] = (s.status[st] || 0) + 1;
    s.connection[c] = (s.connection[c] || 0) + 1;
  }
  return s;
}
