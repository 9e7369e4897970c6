// The session in the page: the state every part reads (ui, the server's state, the set on
// screen), saving it to the server, and small helpers. Parts of the page that must call each
// other go through `hooks` (set by main.ts), which keeps the imports one-way.
import * as api from "./api";
import type { Compatible, State } from "./api";
import { defaults, type Mode, type UiState } from "./state";

export const $ = <T extends HTMLElement = HTMLElement>(id: string) => document.getElementById(id) as T;

export let ui: UiState = defaults();
export let server: State | null = null;
/** The compatible set on screen: its ids and names in set order (null until one is loaded). */
export let set: { ids: string[]; names: string[]; compatible: Compatible } | null = null;

export const setUi = (v: UiState) => (ui = v);
export const setServer = (v: State | null) => (server = v);
export const setSet = (v: typeof set) => (set = v);

/** A server job (correspondence or video) is being followed. */
export const job = { running: false };

export const hooks = {
  /** Redraw what depends on the weights, method and keys, and save (main.ts). */
  changed: (_opts: { picker?: boolean } = {}) => {},
  renderPicker: () => {},
  updateBlend: () => {},
  pollJob: async (_kind: "correspond" | "video") => {},
};

// ------------------------------------------------------------------ saving the session

let saveTimer: number | undefined;
let savePending = false;

/** Forget a pending save (the state was just read from the server). */
export function saveDone() {
  window.clearTimeout(saveTimer);
  savePending = false;
  $("save-status").textContent = "saved";
}

export function save() {
  savePending = true;
  $("save-status").textContent = "saving…";
  window.clearTimeout(saveTimer);
  saveTimer = window.setTimeout(flushSave, 400);
}

export async function flushSave() {
  window.clearTimeout(saveTimer);
  if (!savePending) return;
  savePending = false;
  try {
    await api.putUi(ui);
    if (!savePending) $("save-status").textContent = "saved";
  } catch (e) {
    $("save-status").textContent = `not saved: ${(e as Error).message}`;
  }
}

window.addEventListener("pagehide", () => {
  if (savePending) void api.putUi(ui, true);
});

// ------------------------------------------------------------------ helpers

export function showError(id: string, e: unknown) {
  $(id).textContent = e ? (e instanceof Error ? e.message : String(e)) : "";
}

export function download(blob: Blob, name: string) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 10_000);
}

export const pct = (w: number) => `${(100 * w).toFixed(1)} %`;

export function shapeCount(): number {
  return set ? set.ids.length : server?.shapes.length ?? 0;
}

/** The names the weights refer to: the set's, else the current shapes'. */
export function names(): string[] {
  return set ? set.names : server?.shapes.map((s) => s.name) ?? [];
}

export function modeProblem(mode: Mode, n: number): string | null {
  if (mode === "ngon" && n < 3) return `The N-gon needs 3 or more shapes; there ${n === 1 ? "is" : "are"} ${n}. Sliders are used instead.`;
  if (mode === "tetra" && n !== 4) return `The tetrahedron needs exactly 4 shapes; there ${n === 1 ? "is" : "are"} ${n}. ${n >= 3 ? "The N-gon" : "Sliders"} can be used instead.`;
  return null;
}

/** The weights mode in use: the chosen one, or sliders when its count rule is not met. */
export function activeMode(): Mode {
  return modeProblem(ui.mode, shapeCount()) ? "sliders" : ui.mode;
}

/** Current weights in set order (a shape without a stored weight gets 1/N). */
export function currentWeights(): number[] {
  if (!set) return [];
  const N = set.ids.length;
  return set.ids.map((id) => ui.weights[id] ?? 1 / N);
}

export function setWeights(w: number[]) {
  if (!set) return;
  set.ids.forEach((id, i) => (ui.weights[id] = w[i]));
}

