// Asterism live map · labels that never collide. Every frame that moved something, the labels
// are placed in priority order (the selected robot, the hovered one, places, grid, survey, the
// other robots, then landmark ids when zoomed in): each takes the first of its candidate spots
// that overlaps no label already placed, or is hidden until there is room, or until the robot is
// hovered or selected. Boxes are the texts' own, measured once per text, plus a margin; a spatial
// hash keeps the test for overlaps cheap. Only labels whose spot or visibility changed are
// written to the DOM. A label element with a `__home` (the robots') is in the document only
// while shown, under that parent, so the document holds the visible robot labels alone.
// Coordinates are the overlay's (px, see view.js).
const PAD = 2;      // px kept free on each side of a label
const CELL = 80;    // px: the spatial hash's cell
const sizes = new Map();   // `${class}\n${text}` → { x, y, w, h }: the text's box from its origin
let probe = null;          // a hidden text element that measures

/** The box of text `text` with class `cls` relative to its origin (px), measured once. */
function measure(cls, text) {
  const key = `${cls}\n${text}`;
  let s = sizes.get(key);
  if (s) return s;
  if (!probe || !probe.isConnected) {   // in the overlay, which every label's font comes from
    probe = document.createElementNS('http://www.w3.org/2000/svg', 'text');
    probe.setAttribute('visibility', 'hidden');
    probe.setAttribute('aria-hidden', 'true');
    document.getElementById('overlay').appendChild(probe);
  }
  probe.setAttribute('class', cls);
  probe.textContent = text;
  const b = probe.getBBox();
  s = { x: b.x - PAD, y: b.y - PAD, w: b.width + 2 * PAD, h: b.height + 2 * PAD };
  if (b.width > 0) sizes.set(key, s);   // not laid out yet (hidden page): measure again later
  return s;
}

/** Candidate spots of a label's box (top-left offsets from its anchor), by kind. */
const SPOTS = {
  // Beside a robot's marker (about 13 px in radius): right, left, above, below.
  robot: (w, h) => [[14, -h + 2], [14, -2], [-14 - w, -h + 2], [-14 - w, -2], [-w / 2, -h - 14], [-w / 2, 14]],
  // Under a landmark's LEDs, else above them.
  below: (w, h) => [[-w / 2, 14], [-w / 2, -h - 26]],
  // Where its owner puts its text's origin (grid ticks, place names, survey notes).
  fixed: (w, h, size) => [[size.x, size.y]],
};

/** The hash's keys of the cells box `b` touches. */
function* cells(b) {
  const x0 = Math.floor(b.x / CELL), x1 = Math.floor((b.x + b.w) / CELL);
  const y0 = Math.floor(b.y / CELL), y1 = Math.floor((b.y + b.h) / CELL);
  for (let i = x0; i <= x1; i++) for (let j = y0; j <= y1; j++) yield `${i},${j}`;
}
const overlaps = (a, b) => a.x < b.x + b.w && b.x < a.x + a.w && a.y < b.y + b.h && b.y < a.y + a.h;
function collides(grid, b) {
  for (const k of cells(b)) for (const o of grid.get(k) || []) if (overlaps(o, b)) return true;
  return false;
}
function insert(grid, b) {
  for (const k of cells(b)) { const l = grid.get(k); if (l) l.push(b); else grid.set(k, [b]); }
}
const inside = (p, v) => p[0] >= v.x0 && p[0] <= v.x1 && p[1] >= v.y0 && p[1] <= v.y1;

/** Puts a label with a `__home` into it when shown, takes it out of the document when not. */
function home(el, shown) {
  if (!el.__home) return;
  if (shown && el.parentNode !== el.__home) el.__home.appendChild(el);
  else if (!shown && el.parentNode) el.remove();
}
/** Hides a label that is not placed at all (its owner is hidden, or off at this zoom). */
export function hideLabel(el) {
  if (el.__shown === false) return;
  el.__shown = false;
  el.setAttribute('data-shown', 'false'); el.setAttribute('visibility', 'hidden');
  home(el, false);
}
/** Shows label `it` with its box at `box`, or hides it (null); writes only what changed. */
function show(it, box) {
  const el = it.el, shown = !!box;
  if (el.__shown !== shown) {
    el.__shown = shown;
    el.setAttribute('data-shown', String(shown));
    el.setAttribute('visibility', shown ? 'visible' : 'hidden');
    home(el, shown);
  }
  if (!box) return;
  const x = (box.x - it.size.x).toFixed(1), y = (box.y - it.size.y).toFixed(1);
  if (el.__x !== x) { el.__x = x; el.setAttribute('x', x); }
  if (el.__y !== y) { el.__y = y; el.setAttribute('y', y); }
}

/**
 * Places labels in the order given. A label is { el: its <text>, text, kind: robot | below |
 * fixed, at: [x, y] its anchor (px), must: shown even when it overlaps (the selected robot) }.
 * `bounds` { x0, y0, x1, y1 } is the visible area: a label whose anchor is outside is hidden;
 * no label overlaps a box { x, y, w, h } of `obstacles` (the map's buttons and legend).
 * A `fixed` label's `at` is its text's origin (x, y as SVG has them).
 */
export function placeLabels(labels, bounds, obstacles = []) {
  const grid = new Map();
  for (const b of obstacles) insert(grid, b);
  let shown = 0;
  for (const it of labels) {
    if (it.el.textContent !== it.text) it.el.textContent = it.text;
    it.size = measure(it.el.getAttribute('class'), it.text);
    let box = null;
    if (it.at && inside(it.at, bounds)) {
      const spots = SPOTS[it.kind](it.size.w, it.size.h, it.size);
      for (const [dx, dy] of spots) {
        const b = { x: it.at[0] + dx, y: it.at[1] + dy, w: it.size.w, h: it.size.h };
        if (!collides(grid, b)) { box = b; break; }
      }
      if (!box && it.must) box = { x: it.at[0] + spots[0][0], y: it.at[1] + spots[0][1], w: it.size.w, h: it.size.h };
    }
    if (box) { insert(grid, box); shown++; }
    show(it, box);
  }
  return shown;
}
