// Asterism live map · the server side: the API key, REST requests, stream tokens and the live
// pose stream (an EventSource reopened with a fresh token when it fails), plus the few words
// that read the API's values. No DOM here: app.js shows what these report.

// sessionStorage entries: the API key, the map and the survey last shown
const KEY_STORE = 'asterism.key', MAP_STORE = 'asterism.map', SURVEY_STORE = 'asterism.survey';
const RETRY_FIRST_MS = 1000, RETRY_MAX_MS = 15000;   // stream reconnection back-off, doubling
const DROPPED_RETRY_MS = 500, STOPPING_RETRY_MS = 5000;   // after a `dropped` event
/** The stream's events this page follows; `dropped` is handled here, the rest by the caller. */
const STREAM_EVENTS = ['pose', 'status', 'place', 'connection', 'gap', 'dropped'];

let key = null;                 // the API key in use (null: signed out)
let onRefused = () => {};       // called with (status, message) on a 401 or 403

// ---------- the API's values ----------
export const num = (v) => typeof v === 'number' && isFinite(v);
/** Whether a pose has a position (x, y in metres; null while uninitialized). */
export const hasPose = (p) => !!p && num(p.x) && num(p.y);
/** Whether a place has a region: a polygon [[x m, y m]…] of at least 3 corners. */
export const hasRegion = (p) => Array.isArray(p.region) && p.region.length >= 3;
/** The 2σ ellipse of a horizontal covariance [[xx, xy], [xy, yy]] (m²): semi-axes rx ≥ ry (m),
 *  major axis angle (rad, from +x towards +y). */
export function ellipse2SigmaXY(xx, xy, yy) {
  const mid = (xx + yy) / 2, rad = Math.hypot((xx - yy) / 2, xy);   // eigenvalues mid ± rad, m²
  return { rx: 2 * Math.sqrt(Math.max(mid + rad, 0)), ry: 2 * Math.sqrt(Math.max(mid - rad, 0)),
    angle: 0.5 * Math.atan2(2 * xy, xx - yy) };
}
/** The 2σ ellipse of an (x, y, θ) covariance (3×3, row-major, m² and rad²): its x, y block's. */
export const ellipse2Sigma = (cov) => ellipse2SigmaXY(cov[0], (cov[1] + cov[3]) / 2, cov[4]);
/** A robot's connection state: `online`, `offline` or `connection_broken`. */
export const connOf = (r) => (r.connection && r.connection.state) || 'offline';
/** The edge session id (a decimal string) of a robot's connection, or null. */
export const sessionOf = (r) => (r.connection && r.connection.session) || null;
/** An API value for people: `dead_reckoning` → `dead reckoning`. */
export const label = (s) => String(s || '—').replace(/_/g, ' ');
export const connLabel = (c) => (c === 'connection_broken' ? 'link lost' : label(c));

// ---------- the key ----------
/** Takes `#key=…` (and `#map=…`, `#survey=…`) from the URL into sessionStorage, then clears the
 *  fragment. A `?survey=…` query parameter picks the survey too (the fragment's wins). */
export function readFragment() {
  const query = new URLSearchParams(location.search).get('survey');
  if (query) sessionStorage.setItem(SURVEY_STORE, query);
  const params = new URLSearchParams(location.hash.slice(1));
  if (!['key', 'map', 'survey'].some((k) => params.has(k))) return;
  if (params.get('key')) sessionStorage.setItem(KEY_STORE, params.get('key'));
  if (params.get('map')) sessionStorage.setItem(MAP_STORE, params.get('map'));
  if (params.get('survey')) sessionStorage.setItem(SURVEY_STORE, params.get('survey'));
  history.replaceState(null, '', location.pathname + location.search);
}
/** The key kept for this tab, or null. */
export const savedKey = () => sessionStorage.getItem(KEY_STORE);
/** Uses `k` from now on and keeps it for this tab; null forgets it. */
export function useKey(k) {
  key = k || null;
  if (key) sessionStorage.setItem(KEY_STORE, key); else sessionStorage.removeItem(KEY_STORE);
}
export const hasKey = () => key !== null;
/** The map last shown in this tab, or null. */
export const savedMap = () => sessionStorage.getItem(MAP_STORE);
export const saveMap = (id) => sessionStorage.setItem(MAP_STORE, id);
/** The survey last shown over the map in this tab (a survey id), or null. */
export const savedSurvey = () => sessionStorage.getItem(SURVEY_STORE);
/** Keeps survey `id` for this tab; null or '' (none) forgets it. */
export function saveSurvey(id) {
  if (id) sessionStorage.setItem(SURVEY_STORE, id); else sessionStorage.removeItem(SURVEY_STORE);
}
/** Sets what happens when the server refuses the key (401) or its role (403). */
export function whenRefused(fn) { onRefused = fn; }

// ---------- REST ----------
/** An Error with the HTTP `status` (0: the server could not be reached). */
const failure = (status, message) => Object.assign(new Error(message), { status });
export const isAuth = (e) => !!e && (e.status === 401 || e.status === 403);

/** Fetches JSON with the key; throws a `failure` on a network error or an error status. */
export async function api(path, method = 'GET') {
  let res;
  try {
    res = await fetch(path, { method, cache: 'no-store',
      headers: { Authorization: `Bearer ${key}`, Accept: 'application/json' } });
  } catch (e) { throw failure(0, `cannot reach the server (${e.message})`); }
  const body = await res.json().catch(() => null);   // error bodies are JSON too, mostly
  if (res.ok) return body;
  const message = (body && body.error && body.error.message) || res.statusText;
  if (isAuth(res)) onRefused(res.status, message);
  throw failure(res.status, message);
}

// ---------- the live stream ----------
/**
 * Follows map `mapId`'s live stream until `close()`: mints a stream token, opens the SSE
 * stream at `maxHz` pose events per robot per second, and on an error or a `dropped` event
 * reopens it with a fresh token (EventSource would retry with the old, soon expired one),
 * resuming after the last event received. `setMaxHz(hz)` reopens it at another rate the same
 * way; `maxHz()` is the rate asked.
 *   on:       { pose, status, place, connection, gap } handlers, each given the event's JSON
 *   onState:  called with `connecting`, `live` or `reconnecting`
 *   onNotice: called with a short text for people
 */
export function followStream(mapId, { maxHz, on, onState, onNotice }) {
  let es = null, timer = null, closed = false;
  let retryMs = RETRY_FIRST_MS, lastEventId = null;
  let attempt = 0;   // the latest connect: an earlier one still minting its token gives up

  function stop() {
    clearTimeout(timer);
    if (es) { es.close(); es = null; }
  }
  /** Reopens after `delayMs` (by default the back-off, which then doubles). */
  function retry(delayMs = retryMs) {
    stop();
    onState('reconnecting');
    timer = setTimeout(() => connect(true), delayMs);
    retryMs = Math.min(retryMs * 2, RETRY_MAX_MS);
  }
  async function connect(resume) {
    const mine = ++attempt;
    onState(resume ? 'reconnecting' : 'connecting');
    let token;
    try { token = (await api('/v1/stream-tokens', 'POST')).token; } catch (e) {
      if (!closed && mine === attempt && !isAuth(e)) retry();   // a refused key is onRefused's business
      return;
    }
    if (closed || mine !== attempt) return;
    const q = new URLSearchParams({ token, map: mapId, max_hz: String(maxHz) });
    if (resume && lastEventId) q.set('last_event_id', lastEventId);
    const source = es = new EventSource(`/v1/poses/stream?${q}`);
    source.onopen = () => { retryMs = RETRY_FIRST_MS; onState('live'); };
    source.onerror = () => { if (es === source) retry(); };
    for (const name of STREAM_EVENTS) {
      source.addEventListener(name, (ev) => { if (es === source) receive(name, ev); });
    }
  }
  function receive(name, ev) {
    if (ev.lastEventId) lastEventId = ev.lastEventId;
    let data;
    try { data = JSON.parse(ev.data); } catch (_) { return; }
    if (name !== 'dropped') { if (on[name]) on[name](data); return; }
    onNotice(`The stream was dropped (${label(data.reason)}); resuming…`);
    retry(data.reason === 'server_stopping' ? STOPPING_RETRY_MS : DROPPED_RETRY_MS);
  }

  connect(false);
  return {
    close() { closed = true; stop(); },
    maxHz: () => maxHz,
    setMaxHz(hz) {
      if (hz === maxHz || closed) return;
      maxHz = hz;
      stop();
      connect(true);
    },
  };
}
