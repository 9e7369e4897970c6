// Keyframes in the page: a sorted list of (time, weights) and their interpolation, ported from
// the library (multimorph/animate/keyframes.py: interpolate, smooth_tangents) so that playback
// in the browser shows what the MP4 and GLB exports show.

export const INTERPOLATIONS = ["linear", "step", "smooth"] as const;
export type Interpolation = (typeof INTERPOLATIONS)[number];

export interface Key {
  time: number;
  weights: number[];
}

/** Insert a key keeping times sorted; refuses (returns an error message) a time already used. */
export function addKey(keys: Key[], key: Key): string | null {
  if (!Number.isFinite(key.time)) return "key time: give a number of seconds";
  if (key.time < 0) return "key time: give a time of 0 s or later";
  const same = keys.find((k) => k.time === key.time);
  if (same) return `a key at ${fmtTime(key.time)} s already exists; every key needs its own time (remove it first or pick another time)`;
  keys.push({ time: key.time, weights: key.weights.slice() });
  keys.sort((a, b) => a.time - b.time);
  return null;
}

export const fmtTime = (t: number) => String(Math.round(t * 1000) / 1000);

function sign(x: number) {
  return x > 0 ? 1 : x < 0 ? -1 : 0;
}

/** (K × N) limited Catmull-Rom tangents (library smooth_tangents). */
export function smoothTangents(times: number[], W: number[][]): number[][] {
  const K = times.length;
  const N = W[0]?.length ?? 0;
  const m = W.map(() => new Array(N).fill(0));
  if (K < 3) return m;
  const d: number[][] = [];
  for (let k = 0; k < K - 1; k++) d.push(W[k].map((w, j) => (W[k + 1][j] - w) / (times[k + 1] - times[k])));
  for (let k = 1; k < K - 1; k++) {
    const c = W[k].map((_, j) => (W[k + 1][j] - W[k - 1][j]) / (times[k + 1] - times[k - 1]));
    let scale = 1;
    for (const side of [d[k - 1], d[k]]) {
      let wrong = false;
      let ratio = Infinity;
      for (let j = 0; j < N; j++) {
        if (c[j] === 0) continue;
        if (side[j] === 0 || sign(side[j]) !== sign(c[j])) wrong = true;
        else ratio = Math.min(ratio, (3 * Math.abs(side[j])) / Math.abs(c[j]));
      }
      scale = Math.min(scale, wrong ? 0 : ratio);
    }
    m[k] = c.map((x) => x * scale);
  }
  return m;
}

/** Weights (N) at time t (library interpolate; times outside the keys clamp to the ends). */
export function weightsAt(keys: Key[], t: number, interpolation: Interpolation): number[] {
  const times = keys.map((k) => k.time);
  const W = keys.map((k) => k.weights);
  const K = times.length;
  if (K === 1) return W[0].slice();
  t = Math.min(times[K - 1], Math.max(times[0], t));
  // interval k holds times[k] <= t < times[k+1]; the last key's time belongs to the last interval
  let k = 0;
  while (k < K - 2 && times[k + 1] <= t) k++;
  if (interpolation === "step") return (t >= times[K - 1] ? W[K - 1] : W[k]).slice();
  const h = times[k + 1] - times[k];
  const u = (t - times[k]) / h;
  const w0 = W[k];
  const w1 = W[k + 1];
  const clip = (x: number, j: number) => Math.min(Math.max(w0[j], w1[j]), Math.max(Math.min(w0[j], w1[j]), x));
  if (interpolation === "linear") return w0.map((a, j) => clip(a + u * (w1[j] - a), j));
  const m = smoothTangents(times, W);
  const u2 = u * u;
  const u3 = u2 * u;
  const e = 3 * u2 - 2 * u3;
  return w0.map((a, j) => clip(a + e * (w1[j] - a) + (u3 - 2 * u2 + u) * h * m[k][j] + (u3 - u2) * h * m[k + 1][j], j));
}
