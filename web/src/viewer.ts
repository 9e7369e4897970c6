// The 3D view: one blended mesh (GPU morph targets), an optional "original" overlay, orbit camera.
import * as THREE from "three";
import type { MeshBinary } from "./api";

export interface CameraState {
  theta: number; // azimuth about +z (radians)
  phi: number; // angle from +z (radians)
  radius: number;
  target: [number, number, number];
}

const BLEND_COLOR = 0x9fb8d8;
const ORIGINAL_COLOR = 0xff8c1a;

function vertexNormals(positions: Float32Array, index: THREE.BufferAttribute): Float32Array {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(positions, 3));
  g.setIndex(index);
  g.computeVertexNormals();
  const normals = (g.getAttribute("normal") as THREE.BufferAttribute).array as Float32Array;
  g.dispose();
  return normals;
}

export class Viewer {
  readonly renderer: THREE.WebGLRenderer;
  readonly canvas: HTMLCanvasElement;
  private scene = new THREE.Scene();
  private camera = new THREE.PerspectiveCamera(35, 1, 0.01, 1000);
  private material = new THREE.MeshStandardMaterial({ color: BLEND_COLOR, roughness: 0.55, metalness: 0.05, side: THREE.DoubleSide });
  private mesh: THREE.Mesh | null = null;
  private basePositions: Float32Array | null = null;
  private baseNormals: Float32Array | null = null;
  private overlay: THREE.Mesh | null = null;
  private overlayMaterial = new THREE.MeshBasicMaterial({
    color: ORIGINAL_COLOR,
    wireframe: true,
    transparent: true,
    opacity: 0.6,
    depthTest: true,
  });
  private cam: CameraState = { theta: -Math.PI / 3, phi: Math.PI / 2.6, radius: 6, target: [0, 0, 0] };
  private dirty = true;
  private rigid = false;
  onCameraChange: (c: CameraState) => void = () => {};
  /** Frames drawn (the tests read it to know a frame with the latest weights is on screen). */
  frames = 0;

  constructor(canvas: HTMLCanvasElement) {
    this.canvas = canvas;
    // preserveDrawingBuffer: "save PNG" reads the canvas at any time
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
    this.renderer.setClearColor(0x1e2229);
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x445566, 1.6));
    const key = new THREE.DirectionalLight(0xffffff, 1.8);
    key.position.set(3, -4, 5);
    this.camera.add(key);
    this.scene.add(this.camera);
    this.camera.up.set(0, 0, 1);
    this.bindPointer();
    new ResizeObserver(() => this.resize()).observe(canvas);
    this.resize();
    const loop = () => {
      if (this.dirty) this.draw();
      requestAnimationFrame(loop);
    };
    requestAnimationFrame(loop);
  }

  private resize() {
    const w = this.canvas.clientWidth || 1;
    const h = this.canvas.clientHeight || 1;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  private draw() {
    const { theta, phi, radius, target } = this.cam;
    const t = new THREE.Vector3(...target);
    this.camera.position.set(
      t.x + radius * Math.sin(phi) * Math.cos(theta),
      t.y + radius * Math.sin(phi) * Math.sin(theta),
      t.z + radius * Math.cos(phi),
    );
    this.camera.lookAt(t);
    this.camera.near = radius / 100;
    this.camera.far = radius * 100;
    this.camera.updateProjectionMatrix();
    this.renderer.render(this.scene, this.camera);
    this.dirty = false;
    this.frames++;
  }

  /** Draw now (synchronously), e.g. before reading the canvas. */
  render() {
    this.draw();
  }

  get hasMesh() {
    return this.mesh !== null;
  }

  /** Show a compatible set: shape 0 as the geometry, every other shape as a relative morph target
   *  P_i − P_0, plus one target equal to P_0 so that coefficients need not sum to 1. */
  setMorphSet(set: MeshBinary) {
    this.clearMesh();
    const { N, n } = set;
    const index = new THREE.BufferAttribute(set.faces, 1);
    const shapes: Float32Array[] = [];
    const normals: Float32Array[] = [];
    for (let i = 0; i < N; i++) {
      const P = set.positions.subarray(i * n * 3, (i + 1) * n * 3);
      shapes.push(P);
      normals.push(vertexNormals(new Float32Array(P), index));
    }
    const g = new THREE.BufferGeometry();
    this.basePositions = new Float32Array(shapes[0]);
    this.baseNormals = normals[0];
    g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(shapes[0]), 3));
    g.setAttribute("normal", new THREE.BufferAttribute(new Float32Array(normals[0]), 3));
    g.setIndex(index);
    const dp: THREE.BufferAttribute[] = [];
    const dn: THREE.BufferAttribute[] = [];
    for (let i = 1; i < N; i++) {
      const d = new Float32Array(n * 3);
      const e = new Float32Array(n * 3);
      for (let k = 0; k < n * 3; k++) {
        d[k] = shapes[i][k] - shapes[0][k];
        e[k] = normals[i][k] - normals[0][k];
      }
      dp.push(new THREE.BufferAttribute(d, 3));
      dn.push(new THREE.BufferAttribute(e, 3));
    }
    dp.push(new THREE.BufferAttribute(new Float32Array(shapes[0]), 3));
    dn.push(new THREE.BufferAttribute(new Float32Array(normals[0]), 3));
    g.morphAttributes.position = dp;
    g.morphAttributes.normal = dn;
    g.morphTargetsRelative = true;
    g.computeBoundingSphere();
    this.mesh = new THREE.Mesh(g, this.material);
    this.mesh.updateMorphTargets();
    // the bounding sphere of the base does not cover the other shapes: never cull
    this.mesh.frustumCulled = false;
    this.scene.add(this.mesh);
    this.rigid = false;
    this.dirty = true;
  }

  /** Bounding sphere of all shapes of a set (for framing the camera). */
  static bounds(set: MeshBinary): { center: [number, number, number]; radius: number } {
    const lo = [Infinity, Infinity, Infinity];
    const hi = [-Infinity, -Infinity, -Infinity];
    const P = set.positions;
    for (let k = 0; k < P.length; k += 3) {
      for (let d = 0; d < 3; d++) {
        if (P[k + d] < lo[d]) lo[d] = P[k + d];
        if (P[k + d] > hi[d]) hi[d] = P[k + d];
      }
    }
    const center: [number, number, number] = [0, 1, 2].map((d) => (lo[d] + hi[d]) / 2) as [number, number, number];
    const radius = Math.max(1e-6, Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / 2);
    return { center, radius };
  }

  clearMesh() {
    if (this.mesh) {
      this.scene.remove(this.mesh);
      this.mesh.geometry.dispose();
      this.mesh = null;
    }
    this.dirty = true;
  }

  /** Morph influences for the linear combination M = Σ c_i P_i (c has one entry per shape). */
  setCoefficients(c: number[]) {
    if (!this.mesh) return;
    if (this.rigid) this.restoreBase();
    const inf = this.mesh.morphTargetInfluences!;
    const sum = c.reduce((a, b) => a + b, 0);
    for (let i = 1; i < c.length; i++) inf[i - 1] = c[i];
    // M = P_0 + Σ_{i≥1} c_i (P_i − P_0) + e P_0 equals Σ c_i P_i for e = Σ c − 1
    inf[c.length - 1] = sum - 1;
    this.dirty = true;
  }

  /** Positions computed by the server (the rigid method), n × 3, in the set's vertex order. */
  setPositions(positions: Float32Array) {
    if (!this.mesh) return;
    const g = this.mesh.geometry;
    const pos = g.getAttribute("position") as THREE.BufferAttribute;
    if (positions.length !== pos.array.length) return;
    (pos.array as Float32Array).set(positions);
    pos.needsUpdate = true;
    const nrm = g.getAttribute("normal") as THREE.BufferAttribute;
    (nrm.array as Float32Array).set(vertexNormals(positions, g.getIndex()!));
    nrm.needsUpdate = true;
    this.mesh.morphTargetInfluences!.fill(0);
    this.rigid = true;
    this.dirty = true;
  }

  private restoreBase() {
    if (!this.mesh || !this.basePositions || !this.baseNormals) return;
    const g = this.mesh.geometry;
    const pos = g.getAttribute("position") as THREE.BufferAttribute;
    (pos.array as Float32Array).set(this.basePositions);
    pos.needsUpdate = true;
    const nrm = g.getAttribute("normal") as THREE.BufferAttribute;
    (nrm.array as Float32Array).set(this.baseNormals);
    nrm.needsUpdate = true;
    this.rigid = false;
  }

  /** An original mesh drawn over the blend in another colour (null removes it). */
  setOverlay(mesh: MeshBinary | null) {
    if (this.overlay) {
      this.scene.remove(this.overlay);
      this.overlay.geometry.dispose();
      this.overlay = null;
    }
    if (mesh) {
      const g = new THREE.BufferGeometry();
      g.setAttribute("position", new THREE.BufferAttribute(mesh.positions.slice(0, mesh.n * 3), 3));
      g.setIndex(new THREE.BufferAttribute(mesh.faces, 1));
      this.overlay = new THREE.Mesh(g, this.overlayMaterial);
      this.overlay.frustumCulled = false;
      this.scene.add(this.overlay);
    }
    this.dirty = true;
  }

  set wireframe(on: boolean) {
    this.material.wireframe = on;
    this.dirty = true;
  }

  get wireframe() {
    return this.material.wireframe;
  }

  get cameraState(): CameraState {
    return { ...this.cam, target: [...this.cam.target] };
  }

  set cameraState(c: CameraState) {
    this.cam = { ...c, target: [...c.target] };
    this.dirty = true;
  }

  frame(center: [number, number, number], radius: number) {
    this.cam = { theta: -Math.PI / 3, phi: Math.PI / 2.6, radius: radius * 3.2, target: center };
    this.dirty = true;
    this.onCameraChange(this.cameraState);
  }

  orbit(dTheta: number, dPhi: number) {
    this.cam.theta += dTheta;
    this.cam.phi = Math.min(Math.PI - 0.01, Math.max(0.01, this.cam.phi + dPhi));
    this.changed();
  }

  /** Zoom by a factor (< 1 comes closer). */
  zoom(factor: number) {
    this.cam.radius = Math.min(1e4, Math.max(1e-3, this.cam.radius * factor));
    this.changed();
  }

  /** Move the target across the screen by fractions of the view's height. */
  pan(dx: number, dy: number) {
    const right = new THREE.Vector3();
    const up = new THREE.Vector3();
    this.camera.matrixWorld.extractBasis(right, up, new THREE.Vector3());
    const s = this.cam.radius * Math.tan((this.camera.fov * Math.PI) / 360) * 2;
    const t = this.cam.target;
    for (let d = 0; d < 3; d++) t[d] += (-dx * right.getComponent(d) + dy * up.getComponent(d)) * s;
    this.changed();
  }

  private changed() {
    this.dirty = true;
    this.onCameraChange(this.cameraState);
  }

  private bindPointer() {
    const c = this.canvas;
    let last: { x: number; y: number; button: number } | null = null;
    c.addEventListener("pointerdown", (e) => {
      c.setPointerCapture(e.pointerId);
      last = { x: e.clientX, y: e.clientY, button: e.button };
      c.focus();
    });
    c.addEventListener("pointermove", (e) => {
      if (!last) return;
      const dx = e.clientX - last.x;
      const dy = e.clientY - last.y;
      last = { ...last, x: e.clientX, y: e.clientY };
      const h = c.clientHeight || 1;
      if (last.button === 0 && !e.shiftKey) this.orbit((-dx / h) * Math.PI, (-dy / h) * Math.PI);
      else this.pan(dx / h, dy / h);
    });
    const end = () => (last = null);
    c.addEventListener("pointerup", end);
    c.addEventListener("pointercancel", end);
    c.addEventListener(
      "wheel",
      (e) => {
        e.preventDefault();
        this.zoom(Math.exp(e.deltaY * 0.001));
      },
      { passive: false },
    );
    c.addEventListener("contextmenu", (e) => e.preventDefault());
  }
}
