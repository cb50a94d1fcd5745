// The page's addresses: a view (#/bench, #/profiles, #/runs, #/plans, #/design, #/identify, #/compensate, #/campaigns, #/users)
// or an object in one (#/runs/<id>, #/plans/<id>, #/executions/<id>, #/profiles/<id>, #/campaigns/<id>), in the URL's
// hash so that a reload, a bookmark and back/forward keep them.

export const VIEWS = ["bench", "profiles", "runs", "design", "plans", "identify", "compensate", "campaigns", "users"];
// The view an object kind opens in (an execution is shown beside the plans).
const KINDS = { profiles: "profiles", runs: "runs", plans: "plans", executions: "plans", campaigns: "campaigns" };

/** The address of a view, or of an object of `kind` in its view. */
export function href(kind, id) {
  return id === undefined || id === null ? `#/${kind}` : `#/${kind}/${encodeURIComponent(id)}`;
}

/** `{ view, kind, id }` of a hash; an unknown one is the bench view. */
export function parse(hash) {
  const [kind = "", raw] = hash.replace(/^#\/?/, "").split("/");
  if (raw !== undefined && raw !== "" && kind in KINDS) return { view: KINDS[kind], kind, id: decodeURIComponent(raw) };
  return { view: VIEWS.includes(kind) ? kind : "bench", kind: null, id: null };
}

/** Go to an address (a new history entry; the hashchange listener shows it); false if already there. */
export function go(kind, id) {
  const target = href(kind, id);
  if (location.hash === target) return false;
  location.hash = target;
  return true;
}

/** Note in the history an address the page already shows (no hashchange: nothing is shown again). */
export function record(kind, id) {
  const target = href(kind, id);
  if (location.hash !== target) history.pushState(null, "", target);
}
