// The server's clock as this browser estimates it, and times as the page words them.
// Owns the offset (server ms - browser ms), learnt from the live feed's receive times.

let offset = null;

/** Now on the server's clock (ms since the Unix epoch). */
export const serverNow = () => Date.now() + (offset ?? 0);

/** A live message received on the server at `receivedMs`: the offset is at least that late. */
export function heardAt(receivedMs) {
  const sample = receivedMs - Date.now();
  offset = offset === null ? sample : Math.max(offset, sample);
}

/** Wall-clock time of `ms`, 24-hour. */
export function fmtClock(ms) {
  const d = new Date(ms);
  return d.toLocaleTimeString([], { hour12: false });
}

/** A duration of `s` seconds as m:ss or h:mm:ss. */
export function fmtDuration(s) {
  s = Math.max(0, Math.floor(s));
  const h = Math.floor(s / 3600), m = Math.floor((s % 3600) / 60), r = s % 60;
  const two = (x) => String(x).padStart(2, '0');
  return h ? `${h}:${two(m)}:${two(r)}` : `${two(m)}:${two(r)}`;
}

/** How long ago server time `ms` was, in whole seconds. */
export function ago(ms) {
  return `${Math.max(0, Math.round((serverNow() - ms) / 1000))} s ago`;
}
