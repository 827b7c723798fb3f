// A responder's trail as typed arrays (metres, floors, server ms, gait codes), its
// Douglas-Peucker decimation and the cached Path2D chunks the plan strokes. Owns one
// counter of every change to any trail, which tells the trail layer it is out of date.

/** Trail points per cached Path2D. */
export const CHUNK = 128;

/** Gait of a trail point, as a small code: crawling gets its own mark on the plan. */
export const GAIT_CODES = { walk: 1, run: 2, crawl: 3, shuffle: 4, stairs: 5 };

let changes = 0;

/** Changes whenever a trail, or how one is drawn (a status, a colour), does. */
export const trailsVersion = () => changes;

/** Something that changes how the trails are drawn changed. */
export function trailsChanged() { changes++; }

export class Trail {
  constructor() { this.clear(); }
  clear() {
    this.cap = 256;
    this.n = new Float32Array(this.cap);
    this.e = new Float32Array(this.cap);
    this.f = new Int16Array(this.cap);
    this.t = new Float64Array(this.cap);
    this.g = new Int8Array(this.cap);
    this.len = 0;
    this.lastSeq = 0;
    this.version = (this.version || 0) + 1;
    changes++;
  }
  push(pos, tMs, gait) {
    if (this.len === this.cap) {
      this.cap *= 2;
      for (const k of ['n', 'e', 'f', 't', 'g']) {
        const a = new this[k].constructor(this.cap);
        a.set(this[k]);
        this[k] = a;
      }
    }
    const i = this.len++;
    changes++;
    this.n[i] = pos.north_m; this.e[i] = pos.east_m; this.f[i] = pos.floor; this.t[i] = tMs;
    this.g[i] = GAIT_CODES[gait] || 0;
  }
  // Drops every point from index `len` on (a session re-anchored: its points are reloaded).
  truncate(len) {
    this.len = Math.min(this.len, len);
    this.lastSeq = 0;
    this.version++;
    changes++;
  }
  // The points were reloaded in place: cached paths of them are out of date.
  touch() {
    this.version++;
    changes++;
  }
  // First index with t > tMs.
  upper(tMs) {
    let lo = 0, hi = this.len;
    while (lo < hi) { const mid = (lo + hi) >> 1; if (this.t[mid] <= tMs) lo = mid + 1; else hi = mid; }
    return lo;
  }
}

// Douglas-Peucker over [a, b] of the trail, tolerance tol (m); returns kept indices.
function simplify(tr, a, b, tol) {
  const keep = new Uint8Array(b - a + 1);
  keep[0] = 1; keep[b - a] = 1;
  const stack = [a, b];
  const t2 = tol * tol;
  while (stack.length) {
    const j = stack.pop(), i = stack.pop();
    const x0 = tr.e[i], y0 = tr.n[i], dx = tr.e[j] - x0, dy = tr.n[j] - y0;
    const l2 = dx * dx + dy * dy;
    let best = -1, worst = t2;
    for (let k = i + 1; k < j; k++) {
      const px = tr.e[k] - x0, py = tr.n[k] - y0;
      let d2;
      if (l2 === 0) d2 = px * px + py * py;
      else { const c = px * dy - py * dx; d2 = (c * c) / l2; }
      if (d2 > worst) { worst = d2; best = k; }
    }
    if (best >= 0) { keep[best - a] = 1; stack.push(i, best, best, j); }
  }
  return keep;
}

// A cached chunk of trail `tr` over [a, b] at zoom bucket z, from `cache` (a Map the
// trail's owner keeps and clears): Path2D in metres plus its bbox.
export function chunkPath(tr, cache, z, a, b) {
  const key = `${z}|${a}|${b}`;
  let c = cache.get(key);
  if (c && c.version === tr.version) return c;
  if (cache.size > 1024) cache.clear();
  const tol = 1.0 / Math.pow(2, z);
  const keep = simplify(tr, a, b, tol);
  const p = new Path2D();
  let minE = Infinity, minN = Infinity, maxE = -Infinity, maxN = -Infinity, first = true;
  for (let i = a; i <= b; i++) {
    const e = tr.e[i], n = tr.n[i];
    if (e < minE) minE = e; if (e > maxE) maxE = e; if (n < minN) minN = n; if (n > maxN) maxN = n;
    if (!keep[i - a]) continue;
    if (first) { p.moveTo(e, n); first = false; } else p.lineTo(e, n);
  }
  c = { path: p, minE, minN, maxE, maxN, version: tr.version, vertices: keep.reduce((s, k) => s + k, 0) };
  cache.set(key, c);
  return c;
}
