// The animation panel: keys (add, show, tick and remove), play, pause and scrub with the
// library's interpolations (keys.ts), keys XML through the server, the MP4 and GLB exports.
import * as api from "./api";
import { INTERPOLATIONS, addKey, fmtTime, weightsAt, type Interpolation } from "./keys";
import { $, currentWeights, download, hooks, job, names, pct, save, set, setWeights, showError, ui } from "./store";

const keyTime = $("key-time") as HTMLInputElement;
const timeSlider = $("time") as HTMLInputElement;
const playButton = $("play") as HTMLButtonElement;
const interp = $("interpolation") as HTMLSelectElement;
let playing = false;

function keysBody() {
  return { interpolation: ui.interpolation, times: ui.keys.list.map((k) => k.time), weights: ui.keys.list.map((k) => k.weights) };
}

export function renderKeys() {
  const body = ($("key-table") as HTMLTableElement).tBodies[0];
  const ticked = new Set(Array.from(body.querySelectorAll<HTMLInputElement>("input:checked")).map((b) => b.dataset.time));
  body.replaceChildren();
  const nm = names();
  ui.keys.list.forEach((k) => {
    const tr = document.createElement("tr");
    tr.tabIndex = 0;
    tr.setAttribute("aria-label", `show the blend of the key at ${fmtTime(k.time)} s`);
    const td0 = document.createElement("td");
    const box = document.createElement("input");
    box.type = "checkbox";
    box.dataset.time = String(k.time);
    box.checked = ticked.has(String(k.time));
    box.setAttribute("aria-label", `select key at ${fmtTime(k.time)} s`);
    box.addEventListener("click", (e) => e.stopPropagation());
    td0.append(box);
    const td1 = document.createElement("td");
    td1.textContent = fmtTime(k.time);
    const td2 = document.createElement("td");
    k.weights.forEach((w, i) => {
      const pair = document.createElement("span");
      pair.className = "pair";
      pair.textContent = `${nm[i] ?? i} ${pct(w)}`;
      td2.append(...(i ? [", ", pair] : [pair]));
    });
    tr.append(td0, td1, td2);
    const show = () => {
      pause();
      ui.time = k.time;
      setWeights(k.weights);
      hooks.changed();
    };
    tr.addEventListener("click", show);
    tr.addEventListener("keydown", (e) => {
      if (e.key === "Enter" || e.key === " ") {
        e.preventDefault();
        show();
      }
    });
    if (Math.abs(ui.time - k.time) < 1e-9) tr.classList.add("current");
    body.append(tr);
  });
  $("no-keys").hidden = ui.keys.list.length > 0;
  keyTime.value = String(ui.nextKeyTime);
  interp.value = ui.interpolation;
  const K = ui.keys.list;
  if (K.length) {
    timeSlider.min = String(K[0].time);
    timeSlider.max = String(K.length > 1 ? K[K.length - 1].time : K[0].time + 1);
  }
  timeSlider.value = String(ui.time);
  $("time-readout").textContent = `${fmtTime(ui.time)} s`;
  renderAnimationControls();
}

export function renderAnimationControls() {
  const off = ui.method === "average" || !set;
  const K = ui.keys.list.length;
  for (const id of ["key-time", "add-key", "interpolation", "load-keys", "video-fps", "video-size"]) ($(id) as HTMLInputElement).disabled = off;
  ($("remove-keys") as HTMLButtonElement).disabled = off || K === 0;
  ($("save-keys") as HTMLButtonElement).disabled = off || K === 0;
  playButton.disabled = off || K < 2;
  timeSlider.disabled = off || K < 2;
  ($("record-video") as HTMLButtonElement).disabled = off || K < 2 || job.running;
  ($("export-glb") as HTMLButtonElement).disabled = off;
  $("load-keys-label").classList.toggle("disabled", off);
  $("play-hint").textContent =
    ui.method === "average" ? "The average method ignores weights: animation is off." : K < 2 ? "Play, scrub and video need two keys or more." : "";
  playButton.textContent = playing ? "❚❚ pause" : "▶ play";
  playButton.setAttribute("aria-label", playing ? "pause" : "play");
}

$("add-key").addEventListener("click", () => {
  if (!set) return;
  const t = Number(keyTime.value);
  if (keyTime.value.trim() === "") return showError("key-message", "key time: give a number of seconds");
  const err = addKey(ui.keys.list, { time: t, weights: currentWeights() });
  showError("key-message", err);
  if (!err) {
    ui.keys.ids = set.ids.slice();
    ui.time = t;
    const last = ui.keys.list[ui.keys.list.length - 1].time;
    ui.nextKeyTime = Math.round((Math.max(last, t) + 1) * 1000) / 1000;
    hooks.changed({ picker: false });
  }
});

keyTime.addEventListener("change", () => {
  const t = Number(keyTime.value);
  if (Number.isFinite(t)) {
    ui.nextKeyTime = t;
    save();
  }
});

$("remove-keys").addEventListener("click", () => {
  const body = ($("key-table") as HTMLTableElement).tBodies[0];
  const drop = new Set(Array.from(body.querySelectorAll<HTMLInputElement>("input:checked")).map((b) => Number(b.dataset.time)));
  if (!drop.size) return showError("key-message", "tick the keys to remove first");
  ui.keys.list = ui.keys.list.filter((k) => !drop.has(k.time));
  showError("key-message", null);
  if (ui.keys.list.length < 2) pause();
  hooks.changed({ picker: false });
});

interp.addEventListener("change", () => {
  ui.interpolation = interp.value as Interpolation;
  showAt(ui.time);
});

/** Show the animation's blend at time t. */
function showAt(t: number) {
  ui.time = t;
  if (ui.keys.list.length) setWeights(weightsAt(ui.keys.list, t, ui.interpolation));
  hooks.changed();
}

timeSlider.addEventListener("input", () => {
  pause();
  showAt(Number(timeSlider.value));
});

let lastFrame = 0;
function tick(now: number) {
  if (!playing) return;
  const K = ui.keys.list;
  const t0 = K[0].time;
  const t1 = K[K.length - 1].time;
  let t = ui.time + (now - lastFrame) / 1000;
  lastFrame = now;
  if (t > t1) t = t0 + ((t - t0) % (t1 - t0));
  ui.time = t;
  setWeights(weightsAt(K, t, ui.interpolation));
  hooks.renderPicker();
  hooks.updateBlend();
  timeSlider.value = String(t);
  $("time-readout").textContent = `${fmtTime(t)} s`;
  requestAnimationFrame(tick);
}

function play() {
  if (ui.keys.list.length < 2 || ui.method === "average") return;
  playing = true;
  const K = ui.keys.list;
  if (ui.time < K[0].time || ui.time >= K[K.length - 1].time) ui.time = K[0].time;
  lastFrame = performance.now();
  renderAnimationControls();
  requestAnimationFrame(tick);
}

export function pause() {
  if (!playing) return;
  playing = false;
  renderAnimationControls();
  hooks.changed();
}

playButton.addEventListener("click", () => (playing ? pause() : play()));

$("save-keys").addEventListener("click", async () => {
  showError("key-message", null);
  try {
    download(await api.postBlob("api/keys/xml", keysBody()), "keys.xml");
  } catch (e) {
    showError("key-message", e);
  }
});

$("load-keys").addEventListener("change", async (e) => {
  const input = e.target as HTMLInputElement;
  const f = input.files?.[0];
  input.value = "";
  if (!f || !set) return;
  showError("key-message", null);
  try {
    const k = await api.parseKeys(await f.text());
    if (k.weights.length && k.weights[0].length !== set.ids.length)
      throw new Error(`${f.name}: the keys have ${k.weights[0].length} weights but ${set.ids.length} shapes are in use`);
    pause();
    ui.keys = { ids: set.ids.slice(), list: k.times.map((t, i) => ({ time: t, weights: k.weights[i] })) };
    if ((INTERPOLATIONS as readonly string[]).includes(k.interpolation)) ui.interpolation = k.interpolation as Interpolation;
    $("key-message").textContent = `loaded ${k.times.length} keys from ${f.name}`;
    showAt(k.times[0] ?? 0);
  } catch (err) {
    showError("key-message", err);
  }
});

const videoSize = $("video-size") as HTMLSelectElement;
const videoFps = $("video-fps") as HTMLInputElement;
videoSize.addEventListener("change", () => {
  ui.video.size = videoSize.value;
  save();
});
videoFps.addEventListener("change", () => {
  ui.video.fps = Math.max(1, Math.min(120, Number(videoFps.value) || 30));
  save();
});

$("record-video").addEventListener("click", async () => {
  $("video-status").textContent = "";
  try {
    await api.startVideo({ keys: keysBody(), method: ui.method, use_base_weight: ui.useBaseWeight, fps: ui.video.fps, size: ui.video.size });
    await hooks.pollJob("video");
  } catch (e) {
    showError("video-status", e);
  }
});

$("export-glb").addEventListener("click", async () => {
  $("video-status").textContent = "";
  try {
    const keys = ui.keys.list.length >= 2 ? keysBody() : null;
    download(await api.postBlob("api/export", { keys, method: ui.method, use_base_weight: ui.useBaseWeight }), "multimorph.glb");
  } catch (e) {
    showError("video-status", e);
  }
});

