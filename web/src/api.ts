// The server's HTTP API (see notes/web-api.md, "Endpoints"): typed wrappers, nothing else.

export interface Shape {
  id: string;
  name: string;
  vertices: number;
  faces: number;
  closed_genus0: boolean;
  defect: string | null;
}

export interface CompatibleRow {
  name: string;
  vertices: number;
  error: number | null;
}

export interface Compatible {
  shape_ids: string[];
  names: string[];
  vertices: number;
  faces: number;
  settings: Record<string, unknown>;
  rows: CompatibleRow[];
  stale: boolean;
}

export interface Job {
  kind: "correspond" | "video";
  state: "running" | "done" | "failed";
  stage: string;
  fraction: number;
  error: string | null;
  result: string | null;
}

export interface State {
  shapes: Shape[];
  ui: Record<string, unknown>;
  compatible: Compatible | null;
  job: Job | null;
  samples: string[];
  formats: string[];
  max_upload: number;
}

export interface KeysBody {
  interpolation: string;
  times: number[];
  weights: number[][];
}

/** A mesh binary (MMB1): N shapes of n vertices sharing m faces. */
export interface MeshBinary {
  N: number;
  n: number;
  m: number;
  positions: Float32Array; // N × n × 3, shape-major
  faces: Uint32Array; // m × 3
}

/** An error the server answered ({"error": "one line"}), with its HTTP status. */
export class ApiError extends Error {
  constructor(
    message: string,
    readonly status: number,
  ) {
    super(message);
  }
}

async function check(r: Response): Promise<Response> {
  if (r.ok) return r;
  let message = `${r.status} ${r.statusText}`;
  try {
    const body = await r.json();
    if (body && typeof body.error === "string") message = body.error;
  } catch {
    /* not JSON: keep the status line */
  }
  throw new ApiError(message, r.status);
}

async function json<T>(url: string, init?: RequestInit): Promise<T> {
  const r = await check(await fetch(url, init));
  return (await r.json()) as T;
}

const send = (method: string, body: unknown): RequestInit => ({
  method,
  headers: { "Content-Type": "application/json" },
  body: JSON.stringify(body),
});

export const getState = () => json<State>("api/state");
export const getJob = () => json<Job | null>("api/job");
export const putUi = (ui: unknown, keepalive = false) =>
  json<{ ok: boolean }>("api/ui", { ...send("PUT", ui), keepalive });
export const putOrder = (ids: string[]) => json<{ ok: boolean }>("api/order", send("PUT", { ids }));
export const addSample = (name: string) => json<Shape>("api/shapes/sample", send("POST", { name }));
export const removeShape = (id: string) => json<{ ok: boolean }>(`api/shapes/${encodeURIComponent(id)}`, { method: "DELETE" });

export function uploadShape(file: File): Promise<Shape> {
  return json<Shape>(`api/shapes?name=${encodeURIComponent(file.name)}`, {
    method: "POST",
    headers: { "Content-Type": "application/octet-stream" },
    body: file,
  });
}

export interface CorrespondSettings {
  correspondence: "remesh" | "merge";
  grid: string;
  max_error: number | null;
  max_vertices: number | null;
  features: number | null;
  align: string | null;
}

export const correspond = (s: CorrespondSettings) => json<Job>("api/correspond", send("POST", s));

export interface BlendRequest {
  weights: number[];
  method: string;
  use_base_weight: boolean;
  format: string;
}

/** A binary or file answer of a POST, as a Blob. */
export async function postBlob(url: string, body: unknown): Promise<Blob> {
  const r = await check(await fetch(url, send("POST", body)));
  return await r.blob();
}

export async function blendPositions(req: Omit<BlendRequest, "format">): Promise<Float32Array> {
  const blob = await postBlob("api/blend", { ...req, format: "positions" });
  return new Float32Array(await blob.arrayBuffer());
}

export async function parseKeys(xml: string): Promise<KeysBody> {
  const r = await check(await fetch("api/keys/parse", { method: "POST", headers: { "Content-Type": "application/xml" }, body: xml }));
  return (await r.json()) as KeysBody;
}

export const startVideo = (body: unknown) => json<Job>("api/video", send("POST", body));

export async function importProject(file: File): Promise<State> {
  return json<State>("api/project", { method: "POST", headers: { "Content-Type": "application/json" }, body: file });
}

export async function getMesh(url: string): Promise<MeshBinary> {
  const r = await check(await fetch(url));
  return parseMesh(await r.arrayBuffer());
}

/** Parse the "Mesh binary" layout: "MMB1", uint32 N, n, m, float32 N×n×3, uint32 m×3 (little-endian). */
export function parseMesh(buf: ArrayBuffer): MeshBinary {
  const view = new DataView(buf);
  const magic = String.fromCharCode(...new Uint8Array(buf, 0, 4));
  if (magic !== "MMB1") throw new Error(`mesh binary: starts with '${magic}', not MMB1`);
  const N = view.getUint32(4, true);
  const n = view.getUint32(8, true);
  const m = view.getUint32(12, true);
  const need = 16 + 4 * N * n * 3 + 4 * m * 3;
  if (buf.byteLength !== need) throw new Error(`mesh binary: ${buf.byteLength} bytes, expected ${need}`);
  // copies: the header is 16 bytes, so the typed arrays stay 4-byte aligned views of their own
  const positions = new Float32Array(buf.slice(16, 16 + 4 * N * n * 3));
  const faces = new Uint32Array(buf.slice(16 + 4 * N * n * 3));
  return { N, n, m, positions, faces };
}
