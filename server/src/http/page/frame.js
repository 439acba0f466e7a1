// Asterism live map · one animation frame for everything: stream updates are applied to the map
// once per frame, however many arrived, then the view, then the labels, then the robots'
// canvas. Modules register their work for a phase; anything that changes asks for a frame.
const PHASES = ['data', 'view', 'labels', 'paint'];
const work = { data: [], view: [], labels: [], paint: [] };
let queued = false;

/** Runs `fn` in every frame, in `phase` (`data`: robots updated; `view`: pan and zoom; `labels`;
 *  `paint`: the canvas). */
export function onFrame(phase, fn) { work[phase].push(fn); }
/** Asks for a frame; once however often asked before it runs. */
export function requestFrame() {
  if (queued) return;
  queued = true;
  requestAnimationFrame(runFrame);
}
function runFrame() {
  queued = false;
  for (const phase of PHASES) for (const fn of work[phase]) fn();
}
