// The N-gon picker: a point in the regular N-gon (library coordinates: corner i at
// 90° + 360°·i/N on the unit circle, y up), moved by click, drag or arrow keys. Also used for the
// triangle slice of the tetrahedron picker.
import { polygonCorners, snapToPolygon, type Point } from "./weights";

const SVG = "http://www.w3.org/2000/svg";
const STEP = 0.02; // arrow-key step in polygon units (shift: 5×)
const CORNER_PICK = 0.05; // a click this close to a corner picks the corner

function el<K extends keyof SVGElementTagNameMap>(tag: K, attrs: Record<string, string | number>): SVGElementTagNameMap[K] {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, String(v));
  return e;
}

export class PolygonPicker {
  readonly svg: SVGSVGElement;
  private shape = el("polygon", { class: "ngon-shape" });
  private marker = el("circle", { r: 0.045, class: "ngon-marker" });
  private labels = el("g", { class: "ngon-labels" });
  private names: string[] = [];
  private _point: Point = [0, 0];
  private _disabled = false;
  /** Called with the new point (snapped into the polygon) when the user moves it. */
  onChange: (p: Point) => void = () => {};

  constructor(label: string) {
    this.svg = el("svg", { viewBox: "-1.45 -1.3 2.9 2.6", class: "ngon", tabindex: 0, role: "application" });
    this.svg.setAttribute("aria-label", label);
    this.svg.append(this.shape, this.labels, this.marker);
    this.bind();
  }

  get point(): Point {
    return [this._point[0], this._point[1]];
  }

  /** Corners, one per name (names[i] at corner i). */
  setNames(names: string[]) {
    this.names = names.slice();
    const N = names.length;
    const C = polygonCorners(N);
    this.shape.setAttribute("points", C.map(([x, y]) => `${x},${-y}`).join(" "));
    // fit the view to the polygon (a triangle is lower than it is wide), with room for the labels
    const xs = C.map((c) => c[0]);
    const ys = C.map((c) => -c[1]);
    const [x0, x1, y0, y1] = [Math.min(...xs) - 0.65, Math.max(...xs) + 0.65, Math.min(...ys) - 0.2, Math.max(...ys) + 0.2];
    this.svg.setAttribute("viewBox", `${x0} ${y0} ${x1 - x0} ${y1 - y0}`);
    this.labels.replaceChildren();
    C.forEach(([x, y], i) => {
      this.labels.append(el("circle", { cx: x, cy: -y, r: 0.03, class: "ngon-corner" }));
      const t = el("text", {
        x: x * 1.14,
        y: -y * 1.14 + 0.04,
        "text-anchor": Math.abs(x) < 0.2 ? "middle" : x > 0 ? "start" : "end",
        class: "ngon-label",
      });
      t.textContent = names[i];
      this.labels.append(t);
    });
    this.setPoint(snapToPolygon(this._point, Math.max(N, 1)).point);
  }

  /** Place the marker (no onChange). */
  setPoint(p: Point) {
    this._point = [p[0], p[1]];
    this.marker.setAttribute("cx", String(p[0]));
    this.marker.setAttribute("cy", String(-p[1]));
  }

  set disabled(on: boolean) {
    this._disabled = on;
    this.svg.classList.toggle("disabled", on);
    this.svg.setAttribute("aria-disabled", String(on));
    this.svg.setAttribute("tabindex", on ? "-1" : "0");
  }

  get disabled() {
    return this._disabled;
  }

  private move(p: Point, snapCorners = false) {
    let q = snapToPolygon(p, this.names.length).point;
    if (snapCorners) {
      // a click on (or right beside) a corner takes exactly that shape
      const c = polygonCorners(this.names.length).find(([x, y]) => Math.hypot(x - p[0], y - p[1]) < CORNER_PICK);
      if (c) q = [c[0], c[1]];
    }
    this.setPoint(q);
    this.onChange(this.point);
  }

  /** Client (CSS pixel) coordinates to polygon coordinates. */
  toPolygon(clientX: number, clientY: number): Point {
    const m = this.svg.getScreenCTM();
    if (!m) return [0, 0];
    const q = new DOMPoint(clientX, clientY).matrixTransform(m.inverse());
    return [q.x, -q.y];
  }

  private bind() {
    let dragging = false;
    this.svg.addEventListener("pointerdown", (e) => {
      if (this._disabled || this.names.length < 2) return;
      dragging = true;
      this.svg.setPointerCapture(e.pointerId);
      this.svg.focus();
      this.move(this.toPolygon(e.clientX, e.clientY), true);
      e.preventDefault();
    });
    this.svg.addEventListener("pointermove", (e) => {
      if (dragging) this.move(this.toPolygon(e.clientX, e.clientY));
    });
    const stop = () => (dragging = false);
    this.svg.addEventListener("pointerup", stop);
    this.svg.addEventListener("pointercancel", stop);
    this.svg.addEventListener("keydown", (e) => {
      if (this._disabled) return;
      const s = e.shiftKey ? STEP * 5 : STEP;
      const d: Record<string, Point> = { ArrowLeft: [-s, 0], ArrowRight: [s, 0], ArrowUp: [0, s], ArrowDown: [0, -s] };
      if (e.key in d) {
        this.move([this._point[0] + d[e.key][0], this._point[1] + d[e.key][1]]);
        e.preventDefault();
        e.stopPropagation();
      } else if (e.key === "Home") {
        this.move([0, 0]);
        e.preventDefault();
      }
    });
  }
}
