// The page: wires the controls to the session (store.ts, state.ts), the server (api.ts), the 3D
// view (viewer.ts), the weight pickers (ngon.ts, tetra.ts) and the animation panel (animation.ts).
// One render function per part of the page; every change goes through `changed()`, which redraws
// and saves.
import "./style.css";
import * as api from "./api";
import type { Shape, State } from "./api";
import { renderAnimationControls, renderKeys } from "./animation";
import { PolygonPicker } from "./ngon";
import { restore, type Mode } from "./state";
import {
  $, activeMode, currentWeights, download, flushSave, hooks, job, modeProblem, pct, save, saveDone, server, set,
  setServer, setSet, setUi, setWeights, shapeCount, showError, ui,
} from "./store";
import { TetraPicker } from "./tetra";
import { Viewer } from "./viewer";
import { linearCoefficients, polygonPoint, snapToPolygon, tetraWeights, wachspress, type Method } from "./weights";


const viewer = new Viewer($("view") as HTMLCanvasElement);
const ngon = new PolygonPicker("N-gon weight picker: click or drag, or arrow keys to move the point");
const tetra = new TetraPicker();

// ------------------------------------------------------------------ blending

// The server computes rigid blends: one request at a time, then the latest weights asked for
// meanwhile (so dragging and playback keep updating, and the last answer is the last request)
let rigidBusy = false;
let rigidWanted: { weights: number[]; use_base_weight: boolean } | null = null;

async function pumpRigid() {
  rigidBusy = true;
  while (rigidWanted) {
    const req = rigidWanted;
    rigidWanted = null;
    try {
      const P = await api.blendPositions({ ...req, method: "rigid" });
      if (ui.method === "rigid") viewer.setPositions(P);
    } catch (e) {
      showError("blend-message", e);
    }
  }
  rigidBusy = false;
}

function updateBlend() {
  renderReadout();
  if (!set || !viewer.hasMesh) return;
  const w = currentWeights();
  showError("blend-message", null);
  if (ui.method === "rigid") {
    rigidWanted = { weights: w, use_base_weight: ui.useBaseWeight };
    if (!rigidBusy) void pumpRigid();
    return;
  }
  try {
    viewer.setCoefficients(linearCoefficients(w, ui.method, ui.useBaseWeight));
  } catch (e) {
    showError("blend-message", e);
  }
}

function changed(opts: { picker?: boolean } = {}) {
  if (opts.picker !== false) renderPicker();
  updateBlend();
  renderKeys();
  save();
}

// ------------------------------------------------------------------ screens

function renderScreen() {
  const objects = ui.screen === "objects";
  $("objects-screen").hidden = !objects;
  $("blend-screen").hidden = objects;
  $("tab-objects").setAttribute("aria-pressed", String(objects));
  $("tab-blend").setAttribute("aria-pressed", String(!objects));
}

function goto(screen: "objects" | "blend") {
  ui.screen = screen;
  renderScreen();
  save();
}

$("tab-objects").addEventListener("click", () => goto("objects"));
$("tab-blend").addEventListener("click", () => goto("blend"));
$("to-blend").addEventListener("click", () => goto("blend"));

// ------------------------------------------------------------------ objects screen: shapes

function renderShapes() {
  const list = $("shape-list");
  list.replaceChildren();
  const shapes = server?.shapes ?? [];
  shapes.forEach((s: Shape, i) => {
    const li = document.createElement("li");
    const name = document.createElement("span");
    name.className = "shape-name";
    name.textContent = s.name + (i === 0 ? " (base)" : "");
    const info = document.createElement("span");
    info.className = "hint";
    info.textContent = `${s.vertices.toLocaleString("en")} vertices, ${s.faces.toLocaleString("en")} faces`;
    const up = button("↑", `move ${s.name} up`, () => move(i, -1), i === 0);
    const down = button("↓", `move ${s.name} down`, () => move(i, 1), i === shapes.length - 1);
    const del = button("✕", `remove ${s.name}`, () => remove(s.id));
    li.append(name, info, up, down, del);
    list.append(li);
  });
  $("run-correspondence").toggleAttribute("disabled", shapes.length < 2 || job.running);
  $("run-correspondence").title = shapes.length < 2 ? "add at least two shapes" : "";
}

function button(text: string, label: string, onClick: () => void, disabled = false) {
  const b = document.createElement("button");
  b.type = "button";
  b.textContent = text;
  b.setAttribute("aria-label", label);
  b.title = label;
  b.disabled = disabled;
  b.addEventListener("click", onClick);
  return b;
}

async function refresh() {
  setServer(await api.getState());
  renderShapes();
  renderModes();
  renderCompatible();
}

async function move(i: number, d: number) {
  if (!server) return;
  const ids = server.shapes.map((s) => s.id);
  [ids[i], ids[i + d]] = [ids[i + d], ids[i]];
  try {
    await api.putOrder(ids);
    await refresh();
    // keep the focus on the moved shape's button
    const row = $("shape-list").children[i + d] as HTMLElement | undefined;
    row?.querySelector<HTMLButtonElement>(d < 0 ? "button:not([disabled])" : "button:nth-of-type(2)")?.focus();
  } catch (e) {
    showError("shape-error", e);
  }
}

async function remove(id: string) {
  try {
    await api.removeShape(id);
    delete ui.weights[id];
    if (ui.overlay === id) setOverlay(null);
    await refresh();
    save();
  } catch (e) {
    showError("shape-error", e);
  }
}

async function upload(files: FileList | File[]) {
  showError("shape-error", null);
  const errors: string[] = [];
  for (const f of Array.from(files)) {
    if (server && f.size > server.max_upload) {
      // the server's own message (a body that large may be cut off before its answer arrives)
      const mb = (x: number) => String(Number((x / 2 ** 20).toPrecision(4)));
      const [size, most] =
        mb(f.size) !== mb(server.max_upload) ? [`${mb(f.size)} MB`, `${mb(server.max_upload)} MB`] : [`${f.size} bytes`, `${server.max_upload}-byte`];
      errors.push(`${f.name}: ${size} is over the ${most} upload limit; start the server with --max-upload-mb`);
      continue;
    }
    try {
      $("shape-error").textContent = `uploading ${f.name}…`;
      await api.uploadShape(f);
    } catch (e) {
      errors.push((e as Error).message);
    }
  }
  $("shape-error").textContent = errors.join("\n");
  await refresh();
}

$("file-input").addEventListener("change", async (e) => {
  const input = e.target as HTMLInputElement;
  if (input.files?.length) await upload(input.files);
  input.value = "";
});

const drop = $("drop-zone");
drop.addEventListener("dragover", (e) => {
  e.preventDefault();
  drop.classList.add("over");
});
drop.addEventListener("dragleave", () => drop.classList.remove("over"));
drop.addEventListener("drop", async (e) => {
  e.preventDefault();
  drop.classList.remove("over");
  if (e.dataTransfer?.files.length) await upload(e.dataTransfer.files);
});

$("add-sample").addEventListener("click", async () => {
  showError("shape-error", null);
  try {
    await api.addSample(($("sample-select") as HTMLSelectElement).value);
    await refresh();
  } catch (e) {
    showError("shape-error", e);
  }
});

// ------------------------------------------------------------------ objects screen: weights mode

function renderModes() {
  // the rules speak of the shapes listed (what the next correspondence makes a set of)
  const n = server?.shapes.length ?? 0;
  for (const m of ["ngon", "tetra", "sliders"] as Mode[]) {
    const r = $(`mode-${m}`) as HTMLInputElement;
    r.checked = ui.mode === m;
  }
  const rules = [
    "N-gon: 3 or more shapes, one per corner.",
    "Tetrahedron: exactly 4 shapes.",
    "Sliders: any number of shapes.",
  ];
  const problem = modeProblem(ui.mode, n);
  const inSet = set && set.ids.length !== n ? ` (The set on screen has ${set.ids.length} shapes until the correspondence runs again.)` : "";
  $("mode-rules").textContent = (problem ? problem + " " : "") + rules.join(" ") + inSet;
  $("mode-rules").classList.toggle("note", !!problem);
}

document.querySelectorAll<HTMLInputElement>('input[name="mode"]').forEach((r) =>
  r.addEventListener("change", () => {
    ui.mode = r.value as Mode;
    renderModes();
    changed();
  }),
);

// ------------------------------------------------------------------ objects screen: correspondence

function renderCorrespondenceForm() {
  const c = ui.correspondence;
  ($("corr-kind") as HTMLSelectElement).value = c.correspondence;
  ($("corr-grid") as HTMLInputElement).value = c.grid;
  ($("corr-max-error") as HTMLInputElement).value = c.max_error === null ? "" : String(c.max_error);
  ($("corr-max-vertices") as HTMLInputElement).value = c.max_vertices === null ? "" : String(c.max_vertices);
  ($("corr-features") as HTMLInputElement).value = c.features === null ? "" : String(c.features);
  ($("corr-align") as HTMLSelectElement).value = c.align ?? "";
  const remesh = c.correspondence === "remesh";
  for (const id of ["corr-grid", "corr-max-error", "corr-max-vertices", "corr-features"])
    ($(id) as HTMLInputElement).disabled = !remesh;
}

function readCorrespondenceForm() {
  const num = (id: string) => {
    const v = ($(id) as HTMLInputElement).value.trim();
    return v === "" || !Number.isFinite(Number(v)) ? null : Number(v);
  };
  ui.correspondence = {
    correspondence: ($("corr-kind") as HTMLSelectElement).value as "remesh" | "merge",
    grid: ($("corr-grid") as HTMLInputElement).value.trim() || "ico:4",
    max_error: num("corr-max-error"),
    max_vertices: num("corr-max-vertices"),
    features: num("corr-features"),
    align: ($("corr-align") as HTMLSelectElement).value || null,
  };
  renderCorrespondenceForm();
  save();
}

for (const id of ["corr-kind", "corr-grid", "corr-max-error", "corr-max-vertices", "corr-features", "corr-align"])
  $(id).addEventListener("change", readCorrespondenceForm);


async function pollJob(kind: "correspond" | "video") {
  const bar = $(kind === "correspond" ? "progress" : "video-progress") as HTMLProgressElement;
  const text = $(kind === "correspond" ? "progress-text" : "video-status");
  bar.hidden = false;
  job.running = true;
  renderShapes();
  renderAnimationControls();
  try {
    for (;;) {
      const job = await api.getJob();
      if (!job || job.kind !== kind) break;
      bar.value = job.fraction;
      text.textContent = job.state === "running" ? `${job.stage} ${Math.round(100 * job.fraction)} %` : job.state;
      if (job.state === "failed") {
        showError(kind === "correspond" ? "corr-error" : "video-status", job.error ?? "failed");
        break;
      }
      if (job.state === "done") {
        if (kind === "correspond") {
          text.textContent = "done";
          await refresh();
          await loadSet();
        } else if (job.result) {
          text.replaceChildren("video ready: ");
          const a = document.createElement("a");
          a.href = job.result.replace(/^\//, "");
          a.download = "multimorph.mp4";
          a.textContent = "download the MP4";
          text.append(a);
        }
        break;
      }
      await new Promise((r) => setTimeout(r, 250));
    }
  } catch (e) {
    showError(kind === "correspond" ? "corr-error" : "video-status", e);
  } finally {
    job.running = false;
    renderShapes();
    renderAnimationControls();
  }
}

$("run-correspondence").addEventListener("click", async () => {
  readCorrespondenceForm();
  showError("corr-error", null);
  try {
    await api.correspond(ui.correspondence);
    await pollJob("correspond");
  } catch (e) {
    showError("corr-error", e);
  }
});

function renderCompatible() {
  const c = server?.compatible ?? null;
  const table = $("compat-table") as HTMLTableElement;
  table.hidden = !c;
  $("stale-note").hidden = !c?.stale;
  if (!c) return;
  $("compat-summary").textContent = `${c.names.length} shapes, ${c.vertices.toLocaleString("en")} vertices, ${c.faces.toLocaleString("en")} faces (${String(c.settings.correspondence ?? "")} ${String(c.settings.grid ?? "")})`;
  const body = table.tBodies[0];
  body.replaceChildren();
  const present = new Set(server?.shapes.map((s) => s.id));
  c.rows.forEach((row, i) => {
    const id = c.shape_ids[i];
    const tr = document.createElement("tr");
    const cells = [row.name, row.vertices.toLocaleString("en"), c.vertices.toLocaleString("en"), row.error === null ? "—" : `${(100 * row.error).toFixed(2)} %`];
    for (const t of cells) {
      const td = document.createElement("td");
      td.textContent = t;
      tr.append(td);
    }
    const td = document.createElement("td");
    const box = document.createElement("input");
    box.type = "checkbox";
    box.setAttribute("aria-label", `show original of ${row.name}`);
    box.checked = ui.overlay === id;
    box.disabled = !present.has(id);
    box.addEventListener("change", () => setOverlay(box.checked ? id : null));
    td.append(box);
    tr.append(td);
    body.append(tr);
  });
}

async function setOverlay(id: string | null) {
  ui.overlay = id;
  save();
  renderCompatible();
  if (!id) return viewer.setOverlay(null);
  try {
    viewer.setOverlay(await api.getMesh(`api/shapes/${encodeURIComponent(id)}/mesh.bin`));
  } catch (e) {
    ui.overlay = null;
    showError("corr-error", e);
  }
}

/** Load the server's compatible set into the view and fit the weights and keys to it. */
async function loadSet() {
  const c = server?.compatible ?? null;
  if (!c) {
    setSet(null);
    viewer.clearMesh();
    renderView();
    return;
  }
  const mesh = await api.getMesh("api/compatible.bin");
  const sameSet = !!set && set.ids.join() === c.shape_ids.join();
  setSet({ ids: c.shape_ids.slice(), names: c.names.slice(), compatible: c });
  viewer.setMorphSet(mesh);
  // the saved camera after a reload, the current one for the same shapes, else fit the new set
  if (ui.camera && (firstLoad || sameSet)) viewer.cameraState = ui.camera;
  else {
    const b = Viewer.bounds(mesh);
    viewer.frame(b.center, b.radius);
  }
  fitKeys();
  renderView();
  renderModes();
  changed();
}

/** Keys made for the same shapes (in any order) are reordered to the set; others are cleared. */
function fitKeys() {
  if (!set || !ui.keys.list.length) {
    if (set) ui.keys.ids = set.ids.slice();
    return;
  }
  const k = ui.keys;
  const same = k.ids.length === set.ids.length && set.ids.every((id) => k.ids.includes(id));
  if (!same) {
    $("key-message").textContent = `The ${k.list.length} keys were made for other shapes and were cleared.`;
    ui.keys = { ids: set.ids.slice(), list: [] };
    return;
  }
  const perm = set.ids.map((id) => k.ids.indexOf(id));
  ui.keys = { ids: set.ids.slice(), list: k.list.map((key) => ({ time: key.time, weights: perm.map((j) => key.weights[j]) })) };
}

function renderView() {
  const n = server?.shapes.length ?? 0;
  let message = "";
  if (!set) message = n < 2 ? "Add two or more shapes on the Objects screen, then run the correspondence." : "Run the correspondence to blend the shapes.";
  $("view-message").textContent = message;
  $("view-message").hidden = !message;
}

// ------------------------------------------------------------------ blend screen: method and weights

const methodSelect = $("method") as HTMLSelectElement;
const useBase = $("use-base-weight") as HTMLInputElement;

methodSelect.addEventListener("change", () => {
  ui.method = methodSelect.value as Method;
  changed();
});
useBase.addEventListener("change", () => {
  ui.useBaseWeight = useBase.checked;
  changed();
});

ngon.onChange = (p) => {
  ui.point = p;
  setWeights(wachspress(p, shapeCount()));
  changed({ picker: false });
  renderPickerReadout();
};

tetra.onChange = (s) => {
  ui.tetra = s;
  setWeights(tetra.weights);
  tetra.drawView();
  changed({ picker: false });
};

function renderPicker() {
  methodSelect.value = ui.method;
  useBase.checked = ui.useBaseWeight;
  useBase.disabled = ui.method !== "relative" && ui.method !== "rigid";
  const host = $("picker-host");
  const mode = activeMode();
  const average = ui.method === "average";
  const N = set?.names.length ?? 0;
  host.replaceChildren();
  if (!set) {
    host.textContent = "No compatible set yet.";
    renderPickerReadout();
    return;
  }
  if (mode === "ngon") {
    ngon.setNames(set.names);
    const w = currentWeights();
    // the marker sits at the stored point when it gives the current weights, else at Σ w_i c_i
    const wp = wachspress(ui.point, N);
    const same = wp.every((x, i) => Math.abs(x - w[i]) < 1e-9);
    ngon.setPoint(same ? ui.point : polygonPoint(w));
    ngon.disabled = average;
    host.append(ngon.svg);
  } else if (mode === "tetra") {
    tetra.setNames(set.names);
    tetra.setState(ui.tetra);
    tetra.disabled = average;
    host.append(tetra.root);
  } else {
    const w = currentWeights();
    const table = document.createElement("div");
    table.className = "sliders";
    set.names.forEach((name, i) => {
      const id = `weight-${i}`;
      const label = document.createElement("label");
      label.htmlFor = id;
      label.textContent = name + (i === 0 ? " (base)" : "");
      const input = document.createElement("input");
      input.type = "range";
      input.id = id;
      input.min = "0";
      input.max = "100";
      input.step = "0.1";
      input.value = String(100 * w[i]);
      input.setAttribute("aria-label", `weight of ${name}`);
      input.setAttribute("aria-valuetext", pct(w[i]));
      const baseOff = i === 0 && ui.method === "relative" && !ui.useBaseWeight;
      input.disabled = average || baseOff;
      if (baseOff) input.title = "the base's weight is not used by the relative method unless 'use base weight' is on";
      const out = document.createElement("output");
      out.htmlFor.add(id);
      out.textContent = pct(w[i]);
      input.addEventListener("input", () => {
        ui.weights[set!.ids[i]] = Number(input.value) / 100;
        input.setAttribute("aria-valuetext", pct(Number(input.value) / 100));
        out.textContent = pct(Number(input.value) / 100);
        changed({ picker: false });
      });
      table.append(label, input, out);
    });
    host.append(table);
  }
  renderPickerReadout();
}

function renderPickerReadout() {
  const p = $("point-readout");
  if (set && activeMode() === "ngon") {
    const [x, y] = ngon.point;
    p.textContent = `point (${x.toFixed(3)}, ${y.toFixed(3)})`;
    p.dataset.x = String(x);
    p.dataset.y = String(y);
  } else {
    p.textContent = "";
    delete p.dataset.x;
    delete p.dataset.y;
  }
}

function renderReadout() {
  const ul = $("weights-readout");
  ul.replaceChildren();
  if (!set) return;
  const w = currentWeights();
  let c: number[] | null = null;
  try {
    c = linearCoefficients(w, ui.method === "rigid" ? "relative" : ui.method, ui.useBaseWeight);
  } catch {
    c = null;
  }
  set.names.forEach((name, i) => {
    const li = document.createElement("li");
    const n = document.createElement("span");
    n.className = "name";
    n.textContent = name;
    const v = document.createElement("span");
    v.className = "weight";
    v.dataset.weight = String(w[i]);
    v.textContent = ui.method === "average" ? "ignored" : pct(w[i]);
    li.append(n, v);
    if (c) {
      const k = document.createElement("span");
      k.className = "hint coefficient";
      k.textContent = `× ${c[i].toFixed(3)}`;
      k.title = "coefficient of this shape in the blend";
      li.append(k);
    }
    ul.append(li);
  });
  if (ui.method === "average") {
    const li = document.createElement("li");
    li.className = "hint";
    li.textContent = "average: every shape counts 1/N; weights and animation are off.";
    ul.append(li);
  }
}

// ------------------------------------------------------------------ blend screen: save

$("save-png").addEventListener("click", () => {
  viewer.render();
  const url = viewer.canvas.toDataURL("image/png");
  fetch(url)
    .then((r) => r.blob())
    .then((b) => download(b, "blend.png"));
});

const meshFormat = $("mesh-format") as HTMLSelectElement;
meshFormat.addEventListener("change", () => {
  ui.meshFormat = meshFormat.value;
  save();
});

$("save-mesh").addEventListener("click", async () => {
  showError("save-error", null);
  if (!set) return showError("save-error", "no compatible set yet: run the correspondence first");
  try {
    const f = meshFormat.value;
    const blob = await api.postBlob("api/blend", { weights: currentWeights(), method: ui.method, use_base_weight: ui.useBaseWeight, format: f });
    download(blob, `blend.${f}`);
  } catch (e) {
    showError("save-error", e);
  }
});

// ------------------------------------------------------------------ project file

$("project-export").addEventListener("click", async () => {
  await flushSave();
  const a = document.createElement("a");
  a.href = "api/project";
  a.download = "multimorph-project.json";
  document.body.append(a);
  a.click();
  a.remove();
});

$("project-import").addEventListener("change", async (e) => {
  const input = e.target as HTMLInputElement;
  const f = input.files?.[0];
  input.value = "";
  if (!f) return;
  try {
    await applyState(await api.importProject(f));
  } catch (err) {
    showError("shape-error", err);
  }
});

// ------------------------------------------------------------------ view: keys and help

const wire = $("wireframe") as HTMLInputElement;
function setWireframe(on: boolean) {
  ui.wireframe = on;
  viewer.wireframe = on;
  wire.checked = on;
  save();
}
wire.addEventListener("change", () => setWireframe(wire.checked));
$("zoom-in").addEventListener("click", () => viewer.zoom(1 / 1.15));
$("zoom-out").addEventListener("click", () => viewer.zoom(1.15));
$("reset-view").addEventListener("click", () => {
  if (!set) return;
  api.getMesh("api/compatible.bin").then((m) => {
    const b = Viewer.bounds(m);
    viewer.frame(b.center, b.radius);
  });
});

let cameraTimer: number | undefined;
viewer.onCameraChange = (c) => {
  ui.camera = c;
  window.clearTimeout(cameraTimer);
  cameraTimer = window.setTimeout(save, 300);
};

const help = $("help");
let helpReturn: HTMLElement | null = null;
function toggleHelp(show = help.hidden) {
  if (show) {
    helpReturn = document.activeElement as HTMLElement | null;
    help.hidden = false;
    $("help-close").focus();
  } else {
    help.hidden = true;
    helpReturn?.focus();
  }
}
$("help-button").addEventListener("click", () => toggleHelp(true));
$("help-close").addEventListener("click", () => toggleHelp(false));

document.addEventListener("keydown", (e) => {
  const t = e.target as HTMLElement;
  const typing = t instanceof HTMLInputElement || t instanceof HTMLSelectElement || t instanceof HTMLTextAreaElement;
  if (e.key === "F12") {
    e.preventDefault();
    setWireframe(!ui.wireframe);
    return;
  }
  if (e.key === "F11" || (e.key === "?" && !typing)) {
    e.preventDefault();
    toggleHelp();
    return;
  }
  if (!help.hidden) {
    // a modal dialog: Escape closes it, the focus stays inside
    if (e.key === "Escape") toggleHelp(false);
    else if (e.key === "Tab") {
      e.preventDefault();
      $("help-close").focus();
    }
    return;
  }
  // view keys only where they mean nothing else: on the canvas or on the page itself
  if (t !== viewer.canvas && t !== document.body) return;
  const pan: Record<string, [number, number]> = { ArrowLeft: [-0.05, 0], ArrowRight: [0.05, 0], ArrowUp: [0, -0.05], ArrowDown: [0, 0.05] };
  if (e.key === "+" || e.key === "=") viewer.zoom(1 / 1.15);
  else if (e.key === "-" || e.key === "−") viewer.zoom(1.15);
  else if (e.key in pan) viewer.pan(...pan[e.key]);
  else return;
  e.preventDefault();
});

// ------------------------------------------------------------------ start

Object.assign(hooks, { changed, renderPicker, updateBlend, pollJob });

let firstLoad = true;

async function applyState(s: State) {
  setServer(s);
  setUi(restore(s.ui));
  // a project from elsewhere may carry correspondence settings but no form values of ours
  const used = (s as State & { correspondence?: Record<string, unknown> | null }).correspondence;
  if (!(s.ui && "correspondence" in s.ui) && used) ui.correspondence = restore({ correspondence: used }).correspondence;
  const sel = $("sample-select") as HTMLSelectElement;
  sel.replaceChildren(...s.samples.map((n) => new Option(n, n)));
  $("formats-hint").textContent = `Formats: ${s.formats.join(" ")}; closed genus-0 meshes (no holes or handles); up to ${Math.round(s.max_upload / 2 ** 20)} MB each.`;
  ($("file-input") as HTMLInputElement).accept = s.formats.join(",");
  renderScreen();
  renderShapes();
  renderModes();
  renderCorrespondenceForm();
  renderCompatible();
  meshFormat.value = ui.meshFormat;
  ($("video-size") as HTMLSelectElement).value = ui.video.size;
  ($("video-fps") as HTMLInputElement).value = String(ui.video.fps);
  viewer.wireframe = ui.wireframe;
  wire.checked = ui.wireframe;
  setSet(null);
  await loadSet();
  firstLoad = false;
  if (ui.overlay) await setOverlay(ui.overlay);
  renderPicker();
  renderKeys();
  updateBlend();
  saveDone();
  if (s.job?.state === "running") void pollJob(s.job.kind);
}

async function start() {
  try {
    await applyState(await api.getState());
  } catch (e) {
    $("view-message").textContent = `Cannot reach the multimorph server: ${(e as Error).message}`;
  }
  document.body.dataset.ready = "true";
}

// for the browser tests: frames drawn, the weights in use, the view, the API and the weight
// functions the pickers use (compared with the library's)
(window as unknown as { multimorph: unknown }).multimorph = {
  wachspress,
  snapToPolygon,
  tetraWeights,
  get frames() {
    return viewer.frames;
  },
  get weights() {
    return currentWeights();
  },
  /** No rigid blend asked for and not yet drawn. */
  get rigidIdle() {
    return !rigidBusy && rigidWanted === null;
  },
  viewer,
  api,
};

void start();
