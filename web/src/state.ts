// The page's session state: one object, PUT verbatim to /api/ui (debounced) and read back from
// GET /api/state on load, so that a reload or a server restart finds everything as it was.
import type { CorrespondSettings } from "./api";
import type { Interpolation, Key } from "./keys";
import { INTERPOLATIONS } from "./keys";
import type { TetraState } from "./tetra";
import type { CameraState } from "./viewer";
import { METHODS, type Method, type Point } from "./weights";

export type Mode = "ngon" | "tetra" | "sliders";
export type Screen = "objects" | "blend";

export interface UiState {
  version: 1;
  screen: Screen;
  mode: Mode; // the chosen mode; the one in use falls back to sliders when the count rule fails
  point: Point; // the N-gon point
  tetra: TetraState;
  weights: Record<string, number>; // current weight of each shape, by shape id
  method: Method;
  useBaseWeight: boolean;
  interpolation: Interpolation;
  keys: { ids: string[]; list: Key[] }; // weights of each key in the order of ids
  time: number;
  nextKeyTime: number;
  correspondence: CorrespondSettings;
  meshFormat: string;
  wireframe: boolean;
  camera: CameraState | null;
  overlay: string | null; // id of the shape whose original is drawn over the blend
  video: { fps: number; size: string };
}

export function defaults(): UiState {
  return {
    version: 1,
    screen: "objects",
    mode: "ngon",
    point: [0, 0],
    tetra: { height: 0.25, point: [0, 0] },
    weights: {},
    method: "relative",
    useBaseWeight: false,
    interpolation: "linear",
    keys: { ids: [], list: [] },
    time: 0,
    nextKeyTime: 0,
    correspondence: { correspondence: "remesh", grid: "ico:4", max_error: null, max_vertices: null, features: null, align: null },
    meshFormat: "obj",
    wireframe: false,
    camera: null,
    overlay: null,
    video: { fps: 30, size: "640x480" },
  };
}

const isNum = (x: unknown): x is number => typeof x === "number" && Number.isFinite(x);
const isPoint = (x: unknown): x is Point => Array.isArray(x) && x.length === 2 && x.every(isNum);

/** The stored ui object (any JSON) checked field by field: what is malformed takes its default. */
export function restore(raw: unknown): UiState {
  const d = defaults();
  if (!raw || typeof raw !== "object") return d;
  const r = raw as Record<string, any>;
  const s = d;
  if (r.screen === "objects" || r.screen === "blend") s.screen = r.screen;
  if (["ngon", "tetra", "sliders"].includes(r.mode)) s.mode = r.mode;
  if (isPoint(r.point)) s.point = r.point;
  if (r.tetra && isNum(r.tetra.height) && isPoint(r.tetra.point)) s.tetra = { height: r.tetra.height, point: r.tetra.point };
  if (r.weights && typeof r.weights === "object")
    for (const [k, v] of Object.entries(r.weights)) if (isNum(v)) s.weights[k] = v;
  if ((METHODS as readonly string[]).includes(r.method)) s.method = r.method;
  if (typeof r.useBaseWeight === "boolean") s.useBaseWeight = r.useBaseWeight;
  if ((INTERPOLATIONS as readonly string[]).includes(r.interpolation)) s.interpolation = r.interpolation;
  if (r.keys && Array.isArray(r.keys.ids) && Array.isArray(r.keys.list)) {
    const ids = r.keys.ids.filter((x: unknown) => typeof x === "string");
    const list = r.keys.list.filter(
      (k: any) => k && isNum(k.time) && Array.isArray(k.weights) && k.weights.length === ids.length && k.weights.every(isNum),
    );
    s.keys = { ids, list };
  }
  if (isNum(r.time)) s.time = r.time;
  if (isNum(r.nextKeyTime)) s.nextKeyTime = r.nextKeyTime;
  if (r.correspondence && typeof r.correspondence === "object") {
    const c = r.correspondence;
    if (c.correspondence === "remesh" || c.correspondence === "merge") s.correspondence.correspondence = c.correspondence;
    if (typeof c.grid === "string") s.correspondence.grid = c.grid;
    if (isNum(c.max_error) || c.max_error === null) s.correspondence.max_error = c.max_error;
    if (isNum(c.max_vertices) || c.max_vertices === null) s.correspondence.max_vertices = c.max_vertices;
    if (isNum(c.features) || c.features === null) s.correspondence.features = c.features;
    if (typeof c.align === "string" || c.align === null) s.correspondence.align = c.align;
  }
  if (typeof r.meshFormat === "string") s.meshFormat = r.meshFormat;
  if (typeof r.wireframe === "boolean") s.wireframe = r.wireframe;
  const c = r.camera;
  if (c && isNum(c.theta) && isNum(c.phi) && isNum(c.radius) && Array.isArray(c.target) && c.target.length === 3 && c.target.every(isNum))
    s.camera = { theta: c.theta, phi: c.phi, radius: c.radius, target: c.target };
  if (typeof r.overlay === "string") s.overlay = r.overlay;
  if (r.video && isNum(r.video.fps) && typeof r.video.size === "string") s.video = { fps: r.video.fps, size: r.video.size };
  return s;
}
