"""The `multimorph` command: argument parsing only; every command calls the library."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .errors import MultimorphError


def _cmd_info(args):
    from .mesh.check import format_report, inspect_file

    reports = [inspect_file(path, repair=args.repair) for path in args.meshes]
    if args.json:
        print(json.dumps(reports, indent=2))
    else:
        print("\n\n".join(format_report(r) for r in reports))
    return 0


def _cmd_repair(args):
    from .mesh.io import check_output, read, write
    from .mesh.repair import repair

    check_output(args.output)
    V, F = read(args.mesh)
    V, F, changes = repair(V, F)
    write(args.output, V, F)
    for line in changes or ["nothing to repair"]:
        print(f"{args.mesh}: {line}")
    return 0


def _cmd_samples(args):
    from .samples import write_samples

    for path in write_samples(args.output, resolution=args.resolution, aspect=args.aspect, fmt=args.format):
        print(path)
    return 0


def _cmd_embed(args):
    from .mesh.io import check_output, read, write
    from .sphere.embed import embed

    from tqdm import tqdm

    check_output(args.output)  # before the embedding, which can take a while
    V, F = read(args.mesh)
    with tqdm(total=100, desc="embed", unit="%", leave=False, disable=None, file=sys.stderr,
              bar_format="{desc} {bar} {percentage:3.0f}%") as bar:

        def progress(fraction):
            bar.update(max(0.0, 100.0 * float(fraction) - bar.n))

        S, info = embed(V, F, method=args.method, return_info=True, name=str(args.mesh), progress=progress)
    write(args.output, S, F)
    info["output"] = str(args.output)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        used = info["method"] + (f" (fallback: {info['fallback']})" if info["fallback"] else "")
        print(
            f"{args.mesh}: {used}, {info['vertices']} vertices, {info['folds']} folds, "
            f"angle distortion {info['angle_distortion_mean_deg']:.2f}° mean / "
            f"{info['angle_distortion_max_deg']:.1f}° max, area distortion {info['area_distortion']:.3f}, "
            f"{info['seconds']:.2f} s -> {args.output}"
        )
    return 0


class _StageBars:
    """progress(stage, done, total) drawn as one tqdm bar per stage on stderr (hidden when not a terminal)."""

    def __init__(self):
        self.stage, self.bar = None, None

    def __call__(self, stage, done, total):
        from tqdm import tqdm

        if stage != self.stage:
            self.close()
            self.stage = stage
            self.bar = tqdm(total=total or None, desc=stage, leave=False, disable=None, file=sys.stderr)
        if total and self.bar.total != total:
            self.bar.total = total
        self.bar.n = done
        self.bar.refresh()

    def close(self):
        if self.bar is not None:
            self.bar.close()
        self.stage, self.bar = None, None


def _compatible_set(args, correspond=None):
    """The MorphSet that the command's INPUT... names, made compatible where needed."""
    from .correspond.compatible import load_inputs

    bars = _StageBars()
    try:
        # remesh takes no merge options and merge no remesh options (`_add_set_options`)
        given = {k: getattr(args, k) for k in (*REMESH_OPTIONS, *MERGE_OPTIONS) if hasattr(args, k)}
        return load_inputs(
            args.inputs,
            landmarks_file=args.landmarks,
            repair=args.repair,
            correspond=correspond or args.correspond,
            align=args.align,
            embed_method=args.embed_method,
            progress=bars,
            **given,
        )
    finally:
        bars.close()


def _print_set_report(report, morphset):
    print(f"{len(morphset.names)} shapes, {morphset.P.shape[1]} vertices and {len(morphset.F)} faces each")
    if report.get("feature_angle"):
        print(f"{report['feature_vertices']} grid vertices moved onto creases (faces' normals over "
              f"{report['feature_angle']:g}° apart)")
    for shape in report["shapes"]:
        hd = shape.get("hausdorff")
        print(f"{shape['name']}: {shape['input_vertices']} input vertices"
              + (f", Hausdorff {100 * hd:.3g} % of the diagonal" if hd is not None else ""))
    stages = ", ".join(f"{k} {v:.2f} s" for k, v in report["seconds_per_stage"].items())
    print(f"seconds: {stages}")


def _cmd_correspond(args):
    from .correspond.morphset import save_morphset
    from .mesh.io import check_output

    check_output(args.output, "folder")
    morphset, report = _compatible_set(args, correspond=args.command)
    if report is None:
        raise MultimorphError(f"{args.inputs[0]}: the inputs already share their faces; there is nothing to {args.command}")
    for path in save_morphset(args.output, morphset, fmt=args.format, report=report):
        print(path)
    _print_set_report(report, morphset)
    return 0


def _cmd_blend(args):
    from .blend import blend_command
    from .mesh.io import check_output, write

    check_output(args.output)  # before the inputs are made compatible, which can take a while
    morphset, _ = _compatible_set(args)
    result = blend_command(morphset, weights=args.weights, point=args.point, coords=args.coords,
                           method=args.method, use_base_weight=args.use_base_weight, crease=args.crease)
    write(args.output, result.V, result.F, normals=result.normals)
    result.info["output"] = str(args.output)
    if args.json:
        print(json.dumps(result.info, indent=2))
    else:
        weights = ", ".join(f"{n} {100 * w:.1f} %" for n, w in zip(morphset.names, result.info["weights"]))
        print(f"{args.output}: {args.method} blend of {weights}")
        if result.info.get("snapped"):
            print(f"(the point {','.join(f'{x:g}' for x in result.info['input'])} lies outside the {result.info['space']}: its "
                  f"nearest point {','.join(f'{x:.3g}' for x in result.info['point'])} was used)")
    return 0


def _cmd_render(args):
    from .render import render_file

    info = render_file(args.mesh, args.output, size=args.size, view=args.view, wireframe=args.wireframe,
                       color=args.color, background=args.background, crease=args.crease)
    print(json.dumps(info, indent=2) if args.json else args.output)
    return 0


def _cmd_animate(args):
    from .animate import load_keyframes
    from .mesh.io import check_output
    from .render import render_animation
    from .render.video import output_kind

    check_output(args.output, "folder" if output_kind(args.output) == "frames" else "file")
    morphset, _ = _compatible_set(args)
    keys = load_keyframes(args.keys, objects=len(morphset.names))
    info = render_animation(args.output, morphset, keys, fps=args.fps, size=args.size, method=args.method,
                            use_base_weight=args.use_base_weight, view=args.view, turntable=args.turntable,
                            wireframe=args.wireframe, color=args.color, background=args.background,
                            crease=args.crease, progress=True)
    print(json.dumps(info, indent=2) if args.json else args.output)
    return 0


def _cmd_export(args):
    from .animate import load_keyframes
    from .export import export_gltf
    from .mesh.io import check_output

    check_output(args.output, "file")
    morphset, _ = _compatible_set(args)
    keys = load_keyframes(args.keys, objects=len(morphset.names)) if args.keys else None
    info = export_gltf(args.output, morphset, keys, method=args.method, use_base_weight=args.use_base_weight,
                       fps=args.fps, crease=args.crease, progress=True)
    print(json.dumps(info, indent=2) if args.json else args.output)
    return 0


def _cmd_serve(args):
    from .server import serve

    if not args.max_upload_mb > 0:
        raise MultimorphError(f"--max-upload-mb {args.max_upload_mb:g}: give a positive number of megabytes")
    serve(args.meshes, host=args.host, port=args.port, data_dir=args.data_dir,
          max_upload=int(args.max_upload_mb * 2**20), open_browser=args.open)
    return 0


REMESH_OPTIONS = ("grid", "max_error", "max_vertices", "features")
MERGE_OPTIONS = ("strategy",)


def _add_set_options(p, correspond=None):
    """INPUT... and the options that make raw meshes compatible: correspond "remesh" or "merge"
    (the command of that name) adds that way's options alone, so that the other's are refused
    rather than ignored; None adds --correspond and both ways' options."""
    from .correspond.align import DEFAULT_MODE, MODES
    from .correspond.features import FEATURE_ANGLE
    from .correspond.grids import DEFAULT_GRID
    from .sphere.embed import DEFAULT_METHOD, METHODS

    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="a morph set folder, meshes that share their faces, or closed genus-0 meshes")
    if correspond is None:
        p.add_argument("--correspond", choices=["remesh", "merge"], default="remesh",
                       help="how raw meshes are made compatible (default remesh)")
    if correspond != "merge":
        p.add_argument("--grid", default=DEFAULT_GRID,
                       help="common sphere grid: ico:L, adaptive:K (K vertices refined where the shapes need them), "
                            f"uv:MxP, template:K (0-based input K) or a sphere mesh file (default {DEFAULT_GRID})")
        p.add_argument("--max-error", type=float, default=None, metavar="E",
                       help="refine the grid until every shape is within E of the bounding-box diagonal")
        p.add_argument("--max-vertices", type=int, default=None, metavar="N",
                       help="stop refining at N vertices (with --max-error: default 100000; an adaptive:K grid "
                            "stops at the smaller of K and N)")
        p.add_argument("--features", type=float, default=FEATURE_ANGLE, metavar="DEG",
                       help=f"move grid vertices onto the creases whose faces' normals differ by more than DEG "
                            f"degrees, so that sharp edges stay sharp (default {FEATURE_ANGLE:g}; 0: off)")
    p.add_argument("--align", choices=list(MODES), default=DEFAULT_MODE,
                   help=f"map alignment (default {DEFAULT_MODE}; warp: for poses of one body, also warps the area maps "
                        "so that the shapes' conformal factors agree, a few seconds more per shape)")
    p.add_argument("--landmarks", default=None, metavar="FILE", help="JSON file of corresponding vertex indices per mesh")
    if correspond != "remesh":
        p.add_argument("--strategy", choices=["pairs", "incremental"], default=None, help="merge strategy (default pairs)")
    p.add_argument("--embed-method", choices=list(METHODS), default=DEFAULT_METHOD,
                   help=f"spherical parameterization (default {DEFAULT_METHOD})")
    p.add_argument("--repair", action="store_true", help="apply the safe repairs to raw meshes first")


def _add_blend_options(p):
    from .blend.methods import METHODS

    p.add_argument("--method", choices=list(METHODS), default="relative", help="how weights are read (default relative)")
    p.add_argument("--use-base-weight", action="store_true", help="relative: let the base shape's weight count")
    p.add_argument("--crease", type=float, default=30.0, metavar="DEG", help="crease angle of the normals (default 30)")


def _add_view_options(p):
    from .render.raster import DEFAULT_BACKGROUND, DEFAULT_COLOR, DEFAULT_VIEW

    p.add_argument("--size", default="1280x720", metavar="WxH", help="image size (default 1280x720)")
    p.add_argument("--view", default=DEFAULT_VIEW, metavar="AZ,EL",
                   help="camera azimuth and elevation in degrees (default %s,%s)" % DEFAULT_VIEW)
    p.add_argument("--wireframe", action="store_true", help="draw the edges over the shading")
    p.add_argument("--color", default=DEFAULT_COLOR, help="surface colour: #rrggbb or r,g,b (default light grey)")
    p.add_argument("--background", default=DEFAULT_BACKGROUND, help="background colour, or 'transparent' (default white)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="multimorph", description="Blend many 3D triangle meshes of different connectivity into one."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("info", help="report what a mesh is and whether it can be parameterized")
    p.add_argument("meshes", nargs="+", metavar="MESH")
    p.add_argument("--json", action="store_true", help="print a JSON list, one object per mesh")
    p.add_argument("--repair", action="store_true", help="apply the safe repairs before inspecting")
    p.set_defaults(run=_cmd_info)

    p = sub.add_parser("repair", help="apply the safe repairs and write the result")
    p.add_argument("mesh", metavar="MESH")
    p.add_argument("-o", "--output", required=True, metavar="OUT")
    p.set_defaults(run=_cmd_repair)

    from .sphere.embed import DEFAULT_METHOD, METHODS

    p = sub.add_parser("embed", help="map a closed genus-0 mesh onto the unit sphere (no folds)")
    p.add_argument("mesh", metavar="MESH")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="a mesh file (any format) or .par")
    p.add_argument("--method", choices=list(METHODS), default=DEFAULT_METHOD,
                   help=f"parameterization method (default {DEFAULT_METHOD})")
    p.add_argument("--json", action="store_true", help="print the quality report as JSON")
    p.set_defaults(run=_cmd_embed)

    p = sub.add_parser("samples", help="write the procedural sample shapes")
    p.add_argument("-o", "--output", required=True, metavar="DIR")
    p.add_argument("--resolution", type=int, default=32, help="segments around (default 32)")
    p.add_argument("--aspect", type=float, default=3.0, help="length/width of capsule, pin and hose (default 3)")
    p.add_argument("--format", default="obj", help="file format extension (default obj)")
    p.set_defaults(run=_cmd_samples)

    for name, what in (("remesh", "resample the shapes on one common sphere grid"),
                       ("merge", "overlay the shapes' sphere maps into one exact supermesh")):
        p = sub.add_parser(name, help=f"make meshes compatible: {what}")
        _add_set_options(p, correspond=name)
        p.add_argument("-o", "--output", required=True, metavar="OUTDIR")
        p.add_argument("--format", default="obj", help="mesh format of the outputs (default obj)")
        p.set_defaults(run=_cmd_correspond)

    p = sub.add_parser("blend", help="blend a compatible set by weights")
    _add_set_options(p)
    given = p.add_mutually_exclusive_group(required=True)
    given.add_argument("--weights", metavar="W1,...,WN", help="one weight per shape, 0..1 or percentages (30%%)")
    given.add_argument("--point", metavar="X,Y[,Z]",
                       help="a point in the N-gon (x,y) or the tetrahedron of 4 shapes (x,y,z); write --point=-0.5,0.2 for negatives")
    p.add_argument("--coords", choices=["wachspress", "mean-value"], default="wachspress",
                   help="generalized barycentric coordinates for --point x,y (default wachspress)")
    _add_blend_options(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT")
    p.add_argument("--json", action="store_true", help="print the weights and coefficients used")
    p.set_defaults(run=_cmd_blend)

    p = sub.add_parser("render", help="render a mesh to a PNG, headless")
    p.add_argument("mesh", metavar="MESH")
    p.add_argument("-o", "--output", required=True, metavar="OUT.png")
    _add_view_options(p)
    p.add_argument("--crease", type=float, default=30.0, metavar="DEG", help="crease angle of the normals (default 30)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_cmd_render)

    p = sub.add_parser("animate", help="render a keyframed blend to MP4, GIF, WebM or a frames folder")
    _add_set_options(p)
    p.add_argument("--keys", required=True, metavar="FILE", help="keyframes (.xml or .json)")
    p.add_argument("-o", "--output", required=True, metavar="OUT")
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--turntable", type=float, default=0.0, metavar="TURNS", help="spin the camera this many turns")
    _add_view_options(p)
    _add_blend_options(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_cmd_animate)

    p = sub.add_parser("export", help="export a compatible set as glTF morph targets, with the animation")
    _add_set_options(p)
    p.add_argument("--keys", default=None, metavar="FILE", help="keyframes (.xml or .json) to export as animation")
    p.add_argument("-o", "--output", required=True, metavar="OUT.glb|OUT.gltf")
    p.add_argument("--fps", type=float, default=30.0, help="sampling rate for baked methods (default 30)")
    _add_blend_options(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_cmd_export)

    p = sub.add_parser("serve", help="run the web app on this machine and print its address")
    p.add_argument("meshes", nargs="*", metavar="MESH", help="closed genus-0 meshes to add to the session first")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8765, help="port (default 8765; 0 picks a free one)")
    p.add_argument("--data-dir", default=None, metavar="DIR",
                   help="session folder (default $XDG_DATA_HOME/multimorph/session or ~/.local/share/multimorph/session)")
    p.add_argument("--max-upload-mb", type=float, default=200.0, metavar="MB", help="largest upload (default 200)")
    p.add_argument("--open", action="store_true", help="open the page in the web browser")
    p.set_defaults(run=_cmd_serve)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except MultimorphError as exc:
        print(f"multimorph: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("multimorph: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
