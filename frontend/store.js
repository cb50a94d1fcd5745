// The console's one state store: the bench (state, valve, trip, run, lease, controller), the
// loop's timing, the plan execution going on and the background jobs not yet ended, set only from the stream's frames; views
// subscribe instead of asking the server. While the stream is down the state is stale.

const state = { bench: null, timing: null, execution: null, jobs: [], stale: true };
const listeners = new Set();

/** The state as last set (read-only for views). */
export const current = () => state;

/** Call `listener(state, previous)` on every change; returns the function that unsubscribes. */
export function subscribe(listener) {
  listeners.add(listener);
  return () => listeners.delete(listener);
}

function publish(change) {
  const previous = { ...state };
  Object.assign(state, change);
  for (const listener of listeners) listener(state, previous);
}

/** A stream frame: the newest word on the bench, its timing, the execution and the live jobs. */
export function fromFrame(frame) {
  publish({ bench: frame.bench || null, timing: frame.timing || null, execution: frame.execution || null, jobs: frame.jobs || [], stale: false });
}

/** The stream dropped: what is shown is no longer live until the next frame. */
export function markStale() {
  if (!state.stale) publish({ stale: true });
}
