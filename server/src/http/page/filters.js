// Asterism live map · the fleet summary under the top bar (robots per status and connection,
// each a button that filters by it) and the robot card's search and filters (status,
// connection, place). The filter lives in the page's state; stream updates never touch these
// controls, so what the operator typed or picked stays until they change or clear it.
import { label, connLabel } from './api.js';
import { STATUSES, CONNECTIONS, NO_FILTER, isFiltered, summarize } from './fleet.js';

const SEARCH_MS = 120;   // the search applies this long after the last key
let model = null;        // the page's state: { order, filter, places }
let changed = () => {};  // called with the new filter
let placesKey = null;    // the places the place filter lists, as last filled

const $ = (id) => document.getElementById(id);
const statusLabel = (s) => (s === 'uninitialized' ? 'no pose' : label(s));

/** A summary button for filter `kind` (status, connection) and `value`. */
function chip(kind, value, text) {
  const b = document.createElement('button');
  b.type = 'button';
  b.className = `chip ${kind === 'status' ? 'r-status' : `conn-${value}`}`;
  Object.assign(b.dataset, { filter: kind, value, status: value, count: '0' });
  b.setAttribute('aria-pressed', 'false');
  b.title = `Show only the robots ${kind === 'status' ? 'whose status is' : 'whose connection is'} ${text}`;
  const dot = document.createElement('i'), n = document.createElement('b'), t = document.createElement('span');
  dot.className = 'dot'; n.className = 'n'; n.textContent = '0'; t.textContent = text;
  b.append(dot, n, t);
  b.addEventListener('click', () => set({ [kind]: model.filter[kind] === value ? '' : value }));
  return b;
}
/** `<option>`s for a filter select: "any …", then the values. */
const options = (any, values, text) => [new Option(any, ''), ...values.map((v) => new Option(text(v), v))];

/** Changes part of the filter and tells the page. */
function set(part) {
  const f = { ...model.filter, ...part };
  model.filter = f;
  syncControls();
  changed(f);
}
/** The controls as the filter is (after a chip, a clear, a map switch). */
function syncControls() {
  const f = model.filter;
  if ($('robot-search').value !== f.text) $('robot-search').value = f.text;
  $('filter-status').value = f.status;
  $('filter-connection').value = f.connection;
  $('filter-place').value = f.place;
  $('filter-clear').hidden = !isFiltered(f);
  for (const b of $('summary').querySelectorAll('.chip')) {
    b.setAttribute('aria-pressed', String(f[b.dataset.filter] === b.dataset.value));
  }
}

/** Wires the summary and the filters to the page's state; `onChange(filter)` applies one. */
export function initFilters(state, onChange) {
  model = state;
  changed = onChange;
  $('sum-status').replaceChildren(...STATUSES.map((s) => chip('status', s, statusLabel(s))));
  $('sum-connection').replaceChildren(...CONNECTIONS.map((c) => chip('connection', c, connLabel(c))));
  $('filter-status').replaceChildren(...options('Any status', STATUSES, statusLabel));
  $('filter-connection').replaceChildren(...options('Any connection', CONNECTIONS, connLabel));
  let typing = null;
  const search = $('robot-search');
  search.addEventListener('input', () => {
    clearTimeout(typing);
    typing = setTimeout(() => set({ text: search.value }), SEARCH_MS);
  });
  search.addEventListener('keydown', (e) => {
    if (e.key === 'Escape' && search.value) { e.stopPropagation(); clearTimeout(typing); set({ text: '' }); }
  });
  for (const k of ['status', 'connection', 'place']) {
    $(`filter-${k}`).addEventListener('change', (e) => set({ [k]: e.target.value }));
  }
  $('filter-clear').addEventListener('click', () => { clearTimeout(typing); set({ ...NO_FILTER }); });
  syncControls();
}
/** A map's places changed (or the map): the place filter lists them; a place gone is dropped. */
function fillPlaces() {
  const key = model.places.map((p) => `${p.id}\n${p.name}`).join('\n');
  if (key === placesKey) return;
  placesKey = key;
  const sel = $('filter-place');
  sel.replaceChildren(new Option('Any place', ''), new Option('No place', '-'),
    ...model.places.map((p) => new Option(p.name, p.id)));
  const f = model.filter;
  if (f.place && f.place !== '-' && !model.places.some((p) => p.id === f.place)) set({ place: '' });
  else sel.value = f.place;
}
/** The summary's counts (every robot of the map, whatever the filter) and the place filter. */
export function renderSummary() {
  fillPlaces();
  const s = summarize(model.order);
  $('sum-total').textContent = String(s.total);
  for (const b of $('summary').querySelectorAll('.chip')) {
    const n = String(s[b.dataset.filter][b.dataset.value] || 0);
    if (b.dataset.count !== n) { b.dataset.count = n; b.querySelector('.n').textContent = n; }
  }
}
