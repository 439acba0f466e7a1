// Asterism live map: a map's landmarks and places, and every robot's pose, 2σ ellipse, trail,
// status and connection, live from the pose stream; on request, one of the map's surveys with
// each surveyed LED's 2σ ellipse. Plain ES modules, no dependencies, nothing fetched from
// elsewhere. Stream events only change the page's state; once per animation frame (frame.js)
// the robots that changed are updated, the labels placed and the robots' canvas repainted if
// anything changed, the panel a few times a second. This entry module holds the page's state
// and wires the others:
//   api.js     the key, REST, stream tokens and the live stream
//   fleet.js   natural order, filters, summary counts, the budgets per robot count
//   view.js    the SVG map (and a survey's LEDs), pan and zoom; robots.js the robots' state
//   canvas.js  the robots painted under the SVG, their hit test
//   labels.js  labels that never collide
//   panel.js   the robot list, the details and the places; filters.js the summary and filters
import { api, isAuth, num, hasPose, sessionOf, label, readFragment, savedKey, useKey, hasKey,
  savedMap, saveMap, savedSurvey, saveSurvey, whenRefused, followStream } from './api.js';
import { initView, fitMap, zoomCentre, ZOOM_STEP, showLandmarks, showPlaces, markInView, showSurvey,
  centreOn, mapLabels, overlayBounds, overlayObstacles } from './view.js';
import { drawRobot, drawTrail, removeRobot, repositionRobots, robotLabels } from './robots.js';
import { placeLabels } from './labels.js';
import { paintRobots, robotAt } from './canvas.js';
import { onFrame, requestFrame } from './frame.js';
import { byName, matches, streamHz, trailMax, trailStepMs, NO_FILTER } from './fleet.js';
import { initPanel, schedulePanel, renderPanel, renderDetails, removeItem } from './panel.js';
import { initFilters } from './filters.js';

const TRAIL_S = 60;               // trail: seconds (points and their spacing: fleet.js)
const ROBOTS_REFRESH_MS = 15000;  // REST refresh of the robots (aged statuses, new robots)
const MAPS_REFRESH_MS = 30000;    // REST refresh of the maps, the map document and its places
const RETRY_MS = 5000;            // before loading again what failed to load
const UNKNOWN_ROBOT_MS = 500;     // before reloading the robots for one the stream names first
const SEED_AT_ONCE = 4;           // trajectory reads in flight while the trails are seeded

/**
 * The page's state. A robot record is { id, name, map_id, pose, connection, poseAt (ms, when the
 * pose arrived), poseSession (the edge session of that pose), trail: [[x m, y m, t ms]…] }, plus
 * the map's `gfx` (robots.js) and the panel's `item`.
 */
const state = {
  maps: [], mapId: null, docVersion: null, places: [],   // docVersion: of the map document shown
  robots: new Map(),      // id → robot record
  selected: null,         // the selected robot's id
  follow: false,          // the map keeps the selected robot in its centre
  hovered: null,          // the id of the robot under the pointer
  filter: { ...NO_FILTER },   // the list's and the map's filter (fleet.js)
  events: 0,              // stream events received since the page started
  stream: null,           // the live stream being followed (see followStream)
  surveys: [],            // the map's surveys (SurveyView), as last listed
  surveyWanted: null,     // the survey id the operator picked (or the URL named); null: none
  surveyShown: null,      // { id, status, updated } of the survey drawn, or null
};

// ---------- notices ----------
const $ = (id) => document.getElementById(id);
/** The banner under the top bar: an error, or (`info`) a notice that fades after 8 s. */
function showBanner(text, info) {
  const b = $('banner');
  b.textContent = text; b.className = info ? 'banner info' : 'banner'; b.hidden = !text;
  if (info) setTimeout(() => { if (b.textContent === text) b.hidden = true; }, 8000);
}
function reportError(what, e) { if (!isAuth(e)) showBanner(`Could not load ${what}: ${e.message}`); }
/** The stream indicator: idle, connecting, live, reconnecting or unauthorized. */
function setStreamState(s) {
  $('stream-state').textContent = s; $('conn').dataset.state = s;
  if (s === 'live') showBanner('');
}

// ---------- the key ----------
function askForKey(message) {
  $('auth-error').textContent = message || '';
  $('auth-error').hidden = !message;
  $('auth').hidden = false;
  $('key-input').focus();
}
/** Stops the stream and forgets the key. */
function signOut() { closeStream(); useKey(null); }
/** The server refused the key (401) or its role (403): ask for another. */
function onRefused(status, message) {
  signOut();
  setStreamState('unauthorized');
  const why = status === 403 ? 'This key may not do that' : 'The server refused this API key';
  askForKey(`${why} (${status}${message ? `: ${message}` : ''}).`);
}
function initAuthForm() {
  $('auth-form').addEventListener('submit', (e) => {
    e.preventDefault();
    const key = $('key-input').value.trim();
    if (!key) return;
    useKey(key);
    $('key-input').value = ''; $('auth').hidden = true;
    boot();
  });
  $('sign-out').addEventListener('click', () => { signOut(); setStreamState('idle'); askForKey(); });
}

// ---------- robots ----------
function robotRecord(id) {
  if (!state.robots.has(id)) {
    state.robots.set(id, { id, name: id, map_id: state.mapId, pose: null, connection: null,
      poseAt: 0, poseSession: null, trail: [] });
    sortRobots();
  }
  return state.robots.get(id);
}
let order = null;   // the robot records by name in natural order, sorted when next asked for
Object.defineProperty(state, 'order', { get: () => order || (order = [...state.robots.values()].sort(byName)) });
function sortRobots() { order = null; }
const dirty = new Set();   // ids of the robots to redraw in the next frame
/** Redraws a robot on the map in the next frame, the panel soon. */
function redraw(r) { dirty.add(r.id); requestFrame(); }
/** Redraws every robot (the filter or the selection changed). */
function redrawAll() { for (const id of state.robots.keys()) dirty.add(id); requestFrame(); }
/** Once per frame: the robots that changed, the followed robot (then the view, the labels and
 *  the paint). */
function drawFrame() {
  if (!dirty.size) return;
  for (const id of dirty) {
    const r = state.robots.get(id);
    if (!r) continue;
    const selected = state.selected === id, hidden = !selected && !matches(r, state.filter, state.places);
    drawRobot(r, { selected, hidden });
    if (selected) {
      markInView(r.pose && r.pose.landmarks_in_view);
      if (state.follow && hasPose(r.pose)) centreOn(r.pose.x, r.pose.y);
    }
  }
  dirty.clear();
  schedulePanel();
}
function layoutLabels() {
  const map = mapLabels(), [first, rest] = robotLabels(state.order, state.selected, state.hovered);
  placeLabels([...first, ...map.early, ...rest, ...map.late], overlayBounds(), overlayObstacles());
}
onFrame('data', drawFrame);
onFrame('labels', layoutLabels);
onFrame('paint', () => paintRobots(state.order, state.selected));
/** Whether pose `p` is older than the one shown: a lower `seq` in the same edge session (a new
 *  session numbers its observations afresh). A REST answer can be older than the stream. */
function isOlder(r, p) {
  return !!r.pose && num(p.seq) && num(r.pose.seq) && p.seq < r.pose.seq && r.poseSession === sessionOf(r);
}
/** A new pose (REST or stream), unless older than the one shown: extends the trail
 *  (points spaced by fleet.js's trailStepMs) and redraws the robot. */
function setPose(r, p) {
  if (!p || isOlder(r, p)) return;
  Object.assign(r, { pose: p, poseAt: Date.now(), poseSession: sessionOf(r) });
  const last = r.trail[r.trail.length - 1];
  if (hasPose(p) && (!last || r.poseAt - last[2] >= trailStepMs(state.robots.size))) r.trail.push([p.x, p.y, r.poseAt]);
  pruneTrail(r);
  redraw(r);
}
/** Drops trail points older than TRAIL_S or beyond the points a robot may keep for this many
 *  robots (fleet.js); true when some went. */
function pruneTrail(r) {
  const old = Date.now() - TRAIL_S * 1000;
  let n = 0;
  while (n < r.trail.length && r.trail[n][2] < old) n++;
  n = Math.max(n, r.trail.length - trailMax(state.robots.size));
  if (n > 0) r.trail.splice(0, n);
  return n > 0;
}
function dropRobot(r) { removeRobot(r); removeItem(r); state.robots.delete(r.id); dirty.delete(r.id); sortRobots(); }
/** `GET /v1/robots`: merges the robots of the current map, drops those gone or moved away. */
async function loadRobots() {
  const mapId = state.mapId, { robots } = await api('/v1/robots');
  if (mapId !== state.mapId) return;
  const here = robots.filter((v) => v.map_id === mapId);
  for (const v of here) {
    const r = Object.assign(robotRecord(v.id), { name: v.name, map_id: v.map_id, connection: v.connection });
    setPose(r, v.pose);
    redraw(r);
  }
  const ids = new Set(here.map((v) => v.id));
  for (const r of [...state.robots.values()]) if (!ids.has(r.id)) dropRobot(r);
  sortRobots();
  if (state.selected && !state.robots.has(state.selected)) select(null);
  if (state.stream) state.stream.setMaxHz(streamHz(state.robots.size));
}
/** Starts each robot's trail with its stored poses of the last TRAIL_S seconds (best effort),
 *  SEED_AT_ONCE robots at a time so a large fleet does not queue its history reads at once. */
async function seedTrails() {
  const since = new Date(Date.now() - TRAIL_S * 1000).toISOString(), mapId = state.mapId;
  const queue = [...state.robots.values()];
  const next = async () => {
    for (let r = queue.shift(); r && mapId === state.mapId; r = queue.shift()) await seedTrail(r, since, mapId);
  };
  await Promise.all(Array.from({ length: SEED_AT_ONCE }, next));
}
async function seedTrail(r, since, mapId) {
  const path = `/v1/robots/${encodeURIComponent(r.id)}/trajectory?since=${encodeURIComponent(since)}&limit=1000`;
  const page = await api(path).catch(() => null);
  const rows = page ? page.poses.filter((q) => q.map_id === mapId && hasPose(q)) : [];
  if (!rows.length || mapId !== state.mapId) return;
  // Stamps are on the edge clock: place them relative to the newest, which is about now.
  const newest = Date.parse(rows[rows.length - 1].stamp), now = Date.now(), seeded = [];
  const step = trailStepMs(state.robots.size);
  for (const q of rows) {
    const t = now - (newest - Date.parse(q.stamp));
    if (!seeded.length || t - seeded[seeded.length - 1][2] >= step) seeded.push([q.x, q.y, t]);
  }
  r.trail = seeded.concat(r.trail.filter((q) => q[2] > now));
  pruneTrail(r);
  redraw(r);
}
/** Selects robot `id` (null or unknown: none) on the map and in the panel; the map follows it. */
function select(id) {
  const prev = state.selected;
  state.selected = id && state.robots.has(id) ? id : null;
  state.follow = !!state.selected;
  for (const rid of new Set([prev, state.selected])) if (state.robots.has(rid)) redraw(state.robots.get(rid));
  if (!state.selected) markInView([]);
  renderPanel();
}
/** The world positions of the robots the map shows (the fit includes them). */
const shownPoints = () => state.order.filter((r) => hasPose(r.pose)
  && (r.id === state.selected || matches(r, state.filter, state.places))).map((r) => [r.pose.x, r.pose.y]);
/** Follows the selected robot on the map, or stops (the operator dragged the map). */
function setFollow(on) {
  state.follow = on && !!state.selected;
  if (state.follow) redraw(state.robots.get(state.selected));
  renderDetails();
}
/** The filter changed: the list and the map show the robots that pass it. */
function onFilter(filter) {
  state.filter = filter;
  redrawAll();
  renderPanel();
}

// ---------- the live stream ----------
let robotsReload = null;   // a pending reload for a robot the page did not know yet
/** The record of a robot the stream names, reloading the robots when it is new. */
function streamRobot(id) {
  if (!state.robots.has(id) && !robotsReload) {
    robotsReload = setTimeout(() => { robotsReload = null; loadRobots().catch(() => {}); }, UNKNOWN_ROBOT_MS);
  }
  return robotRecord(id);
}
/** Merges a partial pose (status or place event) and redraws. */
function patchPose(id, fields) { const r = streamRobot(id); r.pose = { ...(r.pose || {}), ...fields }; redraw(r); }
const STREAM_HANDLERS = {
  pose: (d) => { state.events++; setPose(streamRobot(d.robot_id), d); },
  status: (d) => patchPose(d.robot_id, { status: d.status }),
  place: (d) => patchPose(d.robot_id, { place: d.place }),
  connection: (d) => { const r = streamRobot(d.robot_id); r.connection = d.connection; redraw(r); },
  gap: (d) => {
    showBanner(`The stream missed ${d.missed} events; the robots were reloaded.`, true);
    loadRobots().catch(() => {});
  },
};
function openStream() {
  closeStream();
  state.stream = followStream(state.mapId, { maxHz: streamHz(state.robots.size), on: STREAM_HANDLERS,
    onState: setStreamState, onNotice: (text) => showBanner(text, true) });
}
function closeStream() { if (state.stream) { state.stream.close(); state.stream = null; } }

// ---------- maps ----------
async function loadMaps() {
  state.maps = (await api('/v1/maps')).maps;
  const sel = $('map-select');
  sel.replaceChildren(...state.maps.map((m) => new Option(`${m.name} (${m.id})`, m.id)));
  sel.disabled = !state.maps.length;
  if (state.mapId) sel.value = state.mapId;
}
const placesOf = async (id) => (await api(`/v1/maps/${encodeURIComponent(id)}/places`)).places || [];
/** Loads a map's document and places and draws them; fits the view when `fit`. */
async function loadMapDoc(id, fit) {
  const [doc, places] = await Promise.all([api(`/v1/maps/${encodeURIComponent(id)}`), placesOf(id)]);
  if (id !== state.mapId) return;
  const summary = state.maps.find((m) => m.id === id);
  Object.assign(state, { docVersion: summary && summary.version, places });
  showLandmarks(doc); showPlaces(places);
  $('map-empty').textContent = 'This map has no landmarks yet.';
  $('map-empty').hidden = doc.landmarks.length > 0;
  if (fit) fitMap(false);
  schedulePanel();
}
/** Switches to map `id`: its document, places and robots, then its live stream. */
async function selectMap(id) {
  closeStream();
  Object.assign(state, { mapId: id, selected: null, follow: false, hovered: null, surveys: [],
    filter: { ...state.filter, place: '' } });
  saveMap(id);
  $('map-select').value = id;
  fillSurveyPicker(null); drawSurvey(null);
  for (const r of [...state.robots.values()]) dropRobot(r);
  markInView([]);
  renderPanel();
  try {
    await loadMapDoc(id, true);
    await loadRobots();
    if (id !== state.mapId) return;
    fitMap(true);   // the landmarks, places and robots, as the fit button does
    openStream();
    seedTrails();
    loadSurveys(id).catch((e) => reportError('the surveys', e));
  } catch (e) {
    reportError(`map “${id}”`, e);
    if (!isAuth(e)) setTimeout(() => { if (state.mapId === id && !state.stream) selectMap(id); }, RETRY_MS);
  }
}
/** Periodic: the maps (a new version of this one reloads its document), its places and surveys. */
async function refreshMaps() {
  if (!hasKey() || !state.mapId) return;
  loadSurveys(state.mapId).catch((e) => reportError('the surveys', e));
  try {
    await loadMaps();
    const m = state.maps.find((x) => x.id === state.mapId);
    if (m && m.version !== state.docVersion) return await loadMapDoc(m.id, false);
    state.places = await placesOf(state.mapId);
    showPlaces(state.places); schedulePanel();
  } catch (e) { reportError('the maps', e); }
}

// ---------- surveys ----------
const surveysPath = (mapId) => `/v1/maps/${encodeURIComponent(mapId)}/surveys`;
/** The survey picker: "none", then the map's surveys by id and status, with `value` selected;
 *  hidden while the map has no surveys. */
function fillSurveyPicker(value) {
  const sel = $('survey-select');
  sel.replaceChildren(new Option('none', ''),
    ...state.surveys.map((s) => new Option(`${s.id} · ${label(s.status)}`, s.id)));
  sel.value = value || '';
  $('survey-pick').hidden = !state.surveys.length;
  $('survey-reload').disabled = !value;
}
/** What survey `v` shows, or why it shows nothing yet. */
function surveyInfo(v) {
  const r = v.result;
  if (v.status === 'failed') return `Survey ${v.id} failed: ${v.error || 'no reason given'}`;
  if (!r) return `Survey ${v.id} is ${label(v.status)} (${v.frames} frames); solve it to see its LEDs.`;
  const count = (k) => (r.changes || []).filter((c) => c.change === k).length;
  const anchor = (r.anchored_to || []).length ? `anchored to ${r.anchored_to.join(', ')}` : 'frame: the robot’s start';
  return `Survey ${v.id} · ${label(v.status)} · ${(r.leds || []).length} LEDs · ${count('added')} added, `
    + `${count('moved')} moved · ${anchor} · ellipses 2σ, true scale`;
}
/** Draws survey `v` (a SurveyView; null: none) over the map, with its line of information. */
function drawSurvey(v) {
  state.surveyShown = v && { id: v.id, status: v.status, updated: v.updated };
  showSurvey(v && v.result);
  $('legend-survey').hidden = !(v && v.result);
  $('survey-info').hidden = !v;
  $('survey-info').textContent = v ? surveyInfo(v) : '';
}
/** `GET /v1/maps/{id}/surveys`: fills the picker, and draws the wanted survey when it is listed
 *  and changed since drawn (solved meanwhile, say). */
async function loadSurveys(id) {
  const list = (await api(surveysPath(id))).surveys || [];
  if (id !== state.mapId) return;
  state.surveys = list;
  const v = list.find((s) => s.id === state.surveyWanted) || null, shown = state.surveyShown;
  fillSurveyPicker(v && v.id);
  if (!v) { if (shown) drawSurvey(null); return; }
  if (!shown || shown.id !== v.id || shown.status !== v.status || shown.updated !== v.updated) drawSurvey(v);
}
/** The operator picked survey `id` ('' for none), or asked to reload it: fetches it afresh. */
async function pickSurvey(id) {
  state.surveyWanted = id || null;
  saveSurvey(state.surveyWanted);
  $('survey-reload').disabled = !id;
  if (!id) { drawSurvey(null); return; }
  const mapId = state.mapId;
  try {
    const v = await api(`${surveysPath(mapId)}/${encodeURIComponent(id)}`);
    if (mapId === state.mapId && state.surveyWanted === id) drawSurvey(v);
  } catch (e) { reportError(`survey “${id}”`, e); }
}

// ---------- keys and start ----------
/** Page shortcuts: + and − zoom, F or 0 fits the map, / searches, Escape closes the details. */
function onKey(e) {
  if (e.target.closest('input, select, textarea') || e.ctrlKey || e.metaKey || e.altKey) return;
  if (e.key === '/') { e.preventDefault(); $('robot-search').focus(); } else if (e.key === '+' || e.key === '=') zoomCentre(ZOOM_STEP);
  else if (e.key === '-') zoomCentre(1 / ZOOM_STEP);
  else if (e.key === 'f' || e.key === '0') fitMap(true);
  else if (e.key === 'Escape') select(null);
}
let timers = false;
function startTimers() {
  if (timers) return;
  timers = true;
  setInterval(() => {
    if (hasKey() && state.mapId) loadRobots().catch((e) => reportError('the robots', e));
  }, ROBOTS_REFRESH_MS);
  setInterval(refreshMaps, MAPS_REFRESH_MS);
  setInterval(() => {   // trails age out, ages tick, the stream's figures for people and benches
    for (const r of state.robots.values()) if (pruneTrail(r) && hasPose(r.pose)) drawTrail(r);
    renderDetails();
    const c = $('conn'), hz = state.stream ? state.stream.maxHz() : 0;
    c.dataset.events = String(state.events); c.dataset.maxHz = String(hz);
    c.title = hz ? `Live pose stream · at most ${hz} poses a second per robot` : 'Live pose stream';
  }, 1000);
}
/** With a key: the maps, then the remembered (or first) map, and the refresh timers. */
async function boot() {
  try { await loadMaps(); } catch (e) {
    if (!isAuth(e)) { reportError('the maps', e); setTimeout(boot, RETRY_MS); }
    return;
  }
  showBanner('');
  startTimers();
  const want = savedMap();
  const id = state.maps.some((m) => m.id === want) ? want : state.maps.length ? state.maps[0].id : null;
  if (id) return selectMap(id);
  $('map-empty').textContent = 'No maps on this server yet.';
  $('map-empty').hidden = false;
}
function start() {
  readFragment();
  state.surveyWanted = savedSurvey();
  whenRefused(onRefused);
  initAuthForm();
  initView({ select, hover: (id) => { state.hovered = id; requestFrame(); }, panned: () => setFollow(false),
    scaled: repositionRobots, points: shownPoints, robotAt });
  document.addEventListener('keydown', onKey);
  initPanel(state, { select, follow: setFollow });
  initFilters(state, onFilter);
  $('map-select').addEventListener('change', (e) => selectMap(e.target.value));
  $('survey-select').addEventListener('change', (e) => pickSurvey(e.target.value));
  $('survey-reload').addEventListener('click', () => pickSurvey($('survey-select').value));
  useKey(savedKey());
  if (hasKey()) boot(); else askForKey();
}
start();
