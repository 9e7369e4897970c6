// The tetrahedron picker for exactly 4 shapes, as in the original: a height slider slices the
// tetrahedron parallel to the face opposite shape 0's corner, and a point is picked in that
// triangular slice (corners: shapes 1, 2, 3). A small projected drawing shows the 3D point.
import { PolygonPicker } from "./ngon";
import { TETRAHEDRON, tetraPoint, tetraWeights, wachspress, type Point } from "./weights";

const SVG = "http://www.w3.org/2000/svg";

export interface TetraState {
  height: number; // 0..1, the weight of shape 0
  point: Point; // in the slice triangle (polygon coordinates of the 3-gon)
}

export class TetraPicker {
  readonly root = document.createElement("div");
  readonly slice = new PolygonPicker("tetrahedron slice: arrow keys move the point");
  private height = document.createElement("input");
  private heightLabel = document.createElement("label");
  private view = document.createElementNS(SVG, "svg");
  onChange: (s: TetraState) => void = () => {};

  constructor() {
    this.root.className = "tetra";
    this.height.type = "range";
    this.height.min = "0";
    this.height.max = "100";
    this.height.step = "1";
    this.height.id = "tetra-height";
    this.heightLabel.htmlFor = "tetra-height";
    this.view.setAttribute("viewBox", "-1.2 -1.2 2.4 2.4");
    this.view.setAttribute("class", "tetra-view");
    this.view.setAttribute("role", "img");
    const row = document.createElement("div");
    row.className = "tetra-height";
    row.append(this.heightLabel, this.height);
    const pics = document.createElement("div");
    pics.className = "tetra-pics";
    pics.append(this.slice.svg, this.view);
    this.root.append(row, pics);
    this.height.addEventListener("input", () => this.onChange(this.state));
    this.slice.onChange = () => this.onChange(this.state);
  }

  get state(): TetraState {
    return { height: Number(this.height.value) / 100, point: this.slice.point };
  }

  get weights(): number[] {
    const s = this.state;
    return tetraWeights(s.height, wachspress(s.point, 3));
  }

  setNames(names: string[]) {
    this.slice.setNames(names.slice(1, 4));
    this.heightLabel.textContent = `slice height (weight of ${names[0]})`;
    this.height.setAttribute("aria-label", `slice height, weight of ${names[0]}`);
    this.names = names;
    this.drawView();
  }

  private names: string[] = [];

  setState(s: TetraState) {
    this.height.value = String(Math.round(s.height * 100));
    this.slice.setPoint(s.point);
    this.drawView();
  }

  set disabled(on: boolean) {
    this.height.disabled = on;
    this.slice.disabled = on;
  }

  /** The tetrahedron seen obliquely, with the picked 3D point. */
  drawView() {
    const proj = ([x, y, z]: number[]): Point => {
      // rotate about z, then tilt: a fixed oblique view
      const a = 0.5;
      const xr = x * Math.cos(a) - y * Math.sin(a);
      const yr = x * Math.sin(a) + y * Math.cos(a);
      return [xr, -(z * 0.9 + yr * 0.35)];
    };
    const P = TETRAHEDRON.map(proj);
    const w = this.weights;
    const p = proj(tetraPoint(w));
    const edges = [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]];
    const parts = edges.map(([i, j]) => `<line x1="${P[i][0]}" y1="${P[i][1]}" x2="${P[j][0]}" y2="${P[j][1]}" class="tetra-edge"/>`);
    P.forEach(([x, y], i) => {
      const name = (this.names[i] ?? String(i)).replace(/[<&>"]/g, "");
      parts.push(`<text x="${x * 1.05}" y="${y * 1.05}" class="ngon-label" text-anchor="middle">${name}</text>`);
    });
    // the slice: corners 1..3 pulled toward corner 0 by the height
    const h = this.state.height;
    const S = [1, 2, 3].map((i) => proj(TETRAHEDRON[i].map((v, d) => (1 - h) * v + h * TETRAHEDRON[0][d])));
    parts.push(`<polygon points="${S.map((q) => q.join(",")).join(" ")}" class="tetra-slice"/>`);
    parts.push(`<circle cx="${p[0]}" cy="${p[1]}" r="0.05" class="ngon-marker"/>`);
    this.view.innerHTML = parts.join("");
    this.view.setAttribute("aria-label", `tetrahedron with the point at weights ${w.map((x) => (100 * x).toFixed(1) + " %").join(", ")}`);
  }
}
