// The REST API of this server and the commander token it takes. Owns the token (kept in
// the tab's sessionStorage once the server accepted it); every request and the live
// feed's URL carry it from here.

const TOKEN_KEY = 'strider.token';
let token = null;

export const enc = encodeURIComponent;

/** Whether a token is in use (it may not be accepted yet). */
export const hasToken = () => !!token;

/** The token a login left in this tab, if any. */
export const savedToken = () => sessionStorage.getItem(TOKEN_KEY);

/** Uses `t` for every request from now on. */
export function useToken(t) { token = t; }

/** The server took the token: a reload of the tab keeps it. */
export function keepToken() { sessionStorage.setItem(TOKEN_KEY, token); }

/** Uses no token any more, and forgets the kept one. */
export function dropToken() {
  token = null;
  sessionStorage.removeItem(TOKEN_KEY);
}

/** A request with the token; a non-2xx answer throws an Error with `status` and the body's message. */
export async function api(path, opts = {}) {
  const headers = Object.assign({ Authorization: `Bearer ${token}` }, opts.headers || {});
  const r = await fetch(path, Object.assign({}, opts, { headers }));
  if (!r.ok) {
    let msg = `${r.status}`;
    try { const b = await r.json(); msg = `${r.status} ${b.error}: ${b.message}`; } catch (_) { /* not JSON */ }
    const err = new Error(msg);
    err.status = r.status;
    throw err;
  }
  return r;
}

/** The same, its body parsed as JSON. */
export const apiJson = async (path, opts) => (await api(path, opts)).json();

/** The live feed's WebSocket URL on this origin, with the token, resuming after `since`. */
export function liveUrl(since) {
  const u = new URL('/api/v1/live', location.href);
  u.protocol = u.protocol === 'https:' ? 'wss:' : 'ws:';
  u.searchParams.set('token', token);
  if (since !== null) u.searchParams.set('since', String(since));
  return u;
}
