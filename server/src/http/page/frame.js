// Asterism live map · one animation frame for everything: stream updates are applied to the map
// once per frame, however many arrived, then the view, then the labels. Modules register their
// work for a phase; anything that changes asks for a frame.
const PHASES = ['data', 'view', 'labels'];
const work = { data: [], view: [], labels: [] };
let queued = false;

/** Runs `fn` in every frame, in `phase` (`data`: robots drawn; `view`: pan and zoom; `labels`). */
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
