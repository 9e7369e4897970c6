// Weight spaces and blend coefficients, ported line by line from the library
// (multimorph/blend/weights.py: polygon_corners, snap_to_polygon, wachspress;
// multimorph/blend/methods.py: linear_coefficients) so that the page shows the weights the
// library would compute for the same point. Keep the two in step.

export type Point = [number, number];

// |r| below this counts as standing on a corner (as _AT_CORNER in the library)
const AT_CORNER = 1e-100;

/** Corners (N) of the regular N-gon on the unit circle, corner i at 90° + 360°·i/N. */
export function polygonCorners(N: number): Point[] {
  const C: Point[] = [];
  for (let i = 0; i < N; i++) {
    const a = Math.PI / 2 + (2 * Math.PI * i) / N;
    let x = Math.cos(a);
    let y = Math.sin(a);
    // cos(pi/2) is 6e-17, not 0: make the exactly representable corners exact
    if (Math.abs(x) < 1e-15) x = 0;
    if (Math.abs(y) < 1e-15) y = 0;
    C.push([x, y]);
  }
  return C;
}

const cross = (a: Point, b: Point) => a[0] * b[1] - a[1] * b[0];

/** Closest point of every edge j (corner j to j + 1): the point, its edge parameter t, distance². */
function edgeProjections(X: Point, C: Point[]) {
  const N = C.length;
  const out: { q: Point; t: number; d2: number }[] = [];
  for (let j = 0; j < N; j++) {
    const A = C[j];
    const B = C[(j + 1) % N];
    const E: Point = [B[0] - A[0], B[1] - A[1]];
    const ee = E[0] * E[0] + E[1] * E[1];
    const t = Math.min(1, Math.max(0, ((X[0] - A[0]) * E[0] + (X[1] - A[1]) * E[1]) / ee));
    const q: Point = [A[0] + t * E[0], A[1] + t * E[1]];
    const d2 = (q[0] - X[0]) * (q[0] - X[0]) + (q[1] - X[1]) * (q[1] - X[1]);
    out.push({ q, t, d2 });
  }
  return out;
}

function argminD2(P: { d2: number }[]): number {
  let j = 0;
  for (let i = 1; i < P.length; i++) if (P[i].d2 < P[j].d2) j = i;
  return j;
}

/** A point outside the regular N-gon moved to the closest boundary point; inside points unchanged. */
export function snapToPolygon(X: Point, N: number): { point: Point; moved: boolean } {
  const C = polygonCorners(N);
  if (N === 1) return { point: [C[0][0], C[0][1]], moved: X[0] !== C[0][0] || X[1] !== C[0][1] };
  let outside = true; // a segment has no inside: every point is projected
  if (N > 2) {
    outside = false;
    for (let j = 0; j < N; j++) {
      const r: Point = [C[j][0] - X[0], C[j][1] - X[1]];
      const s = C[(j + 1) % N];
      const rn: Point = [s[0] - X[0], s[1] - X[1]];
      if (cross(r, rn) < 0) outside = true;
    }
  }
  if (!outside) return { point: [X[0], X[1]], moved: false };
  const P = edgeProjections(X, C);
  const q = P[argminD2(P)].q;
  return { point: [q[0], q[1]], moved: q[0] !== X[0] || q[1] !== X[1] };
}

/** Product of M[(i + 1 + s) % N] for s < N − 2: all but entries i − 1 and i (cyclic). */
function prodExcept(M: number[], i: number, N: number): number {
  let p = 1;
  for (let s = 0; s < N - 2; s++) p *= M[(i + 1 + s) % N];
  return p;
}

/** Wachspress coordinates (N) of a point in the regular N-gon (outside points are snapped
 *  first); they are >= 0, sum to 1, exact at corners and linear on edges, as in the library. */
export function wachspress(point: Point, N: number): number[] {
  if (N === 1) return [1];
  const X = snapToPolygon(point, N).point;
  if (N === 2) {
    const t = Math.min(1, Math.max(0, (1 - X[1]) / 2));
    return [1 - t, t];
  }
  const C = polygonCorners(N);
  const R: Point[] = C.map((c) => [c[0] - X[0], c[1] - X[1]]);
  // A_j = area(x, v_j, v_{j+1}) >= 0 inside; clamped so rounding on an edge cannot go negative
  const A = R.map((r, j) => Math.max(0.5 * cross(r, R[(j + 1) % N]), 0));
  let W: number[] = [];
  for (let i = 0; i < N; i++) {
    const prev = C[(i - 1 + N) % N];
    const nxt = C[(i + 1) % N];
    const corner = 0.5 * cross([C[i][0] - prev[0], C[i][1] - prev[1]], [nxt[0] - C[i][0], nxt[1] - C[i][1]]);
    W.push(corner * prodExcept(A, i, N));
  }
  const r = R.map((v) => Math.hypot(v[0], v[1]));
  let nearest = 0;
  for (let i = 1; i < N; i++) if (r[i] < r[nearest]) nearest = i;
  const total = W.reduce((s, w) => s + w, 0);
  if (r[nearest] <= AT_CORNER || !(total > 0) || !Number.isFinite(total)) {
    W = W.map((_, i) => (i === nearest ? 1 : 0));
  } else {
    W = W.map((w) => w / total);
  }
  // points exactly on an edge get the exact linear interpolation of its two corners
  const P = edgeProjections(X, C);
  const j = argminD2(P);
  if (P[j].d2 === 0) {
    W = new Array(N).fill(0);
    W[j] = 1 - P[j].t;
    W[(j + 1) % N] += P[j].t;
  }
  return W;
}

/** The point Σ w_i corner_i: where the N-gon marker goes for weights that came from elsewhere. */
export function polygonPoint(weights: number[]): Point {
  const C = polygonCorners(weights.length);
  const s = weights.reduce((a, b) => a + b, 0) || 1;
  let x = 0;
  let y = 0;
  weights.forEach((w, i) => {
    x += (w / s) * C[i][0];
    y += (w / s) * C[i][1];
  });
  return [x, y];
}

// ------------------------------------------------------------------ the tetrahedron (4 shapes)

/** The library's TETRAHEDRON: corners inscribed in the unit sphere. */
export const TETRAHEDRON: [number, number, number][] = [
  [1, 1, 1],
  [1, -1, -1],
  [-1, 1, -1],
  [-1, -1, 1],
].map((v) => v.map((x) => x / Math.sqrt(3)) as [number, number, number]);

/** Tetrahedron weights from the slice picker: `height` in [0, 1] is the weight of shape 0 (the
 *  slice through the tetrahedron parallel to the face opposite corner 0), and `b` the barycentric
 *  coordinates (3) of the point in that slice, a triangle with corners 1, 2, 3. These are the exact
 *  barycentric coordinates of the 3D point Σ w_i T_i (library: tetrahedron_coordinates). */
export function tetraWeights(height: number, b: number[]): number[] {
  const h = Math.min(1, Math.max(0, height));
  return [h, (1 - h) * b[0], (1 - h) * b[1], (1 - h) * b[2]];
}

/** The 3D point (library coordinates) of tetrahedron weights (4). */
export function tetraPoint(w: number[]): [number, number, number] {
  const p: [number, number, number] = [0, 0, 0];
  for (let i = 0; i < 4; i++) for (let d = 0; d < 3; d++) p[d] += w[i] * TETRAHEDRON[i][d];
  return p;
}

// ------------------------------------------------------------------ blend methods

export const METHODS = ["relative", "weighted", "average", "rigid"] as const;
export type Method = (typeof METHODS)[number];

/** Coefficients c (N) with M = Σ c_i P_i (library linear_coefficients); throws with the library's
 *  message when `weighted` weights sum to 0. `rigid` uses relative's coefficients. */
export function linearCoefficients(w: number[], method: Method, useBaseWeight: boolean): number[] {
  const N = w.length;
  if (method === "average") return new Array(N).fill(1 / N);
  if (method === "weighted") {
    const total = w.reduce((a, b) => a + b, 0);
    const big = Math.max(1, ...w.map(Math.abs));
    if (!(Math.abs(total) > 1e-12 * big)) {
      throw new Error(
        "weights: they sum to 0, so the weighted blend Σ w_i T_i / Σ w_i is undefined; give at least one weight > 0",
      );
    }
    return w.map((x) => x / total);
  }
  const c = w.slice();
  if (!useBaseWeight) c[0] = 1 - w.slice(1).reduce((a, b) => a + b, 0);
  return c;
}
