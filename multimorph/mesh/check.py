"""What a mesh is, and whether it can be mapped to the sphere.

Definitions used in the report (all from the face indices, except the measures and coincidence):
- vertices, faces: as stored, unreferenced vertices included.
- components: pieces of faces connected through shared vertices (unreferenced vertices are not
  pieces).
- euler: V - E + F with V the referenced vertices only and E the distinct undirected edges, so
  that unreferenced vertices do not shift it.
- genus: (2 * components - euler - boundary_loops) / 2, defined (an int) only for manifold
  meshes; None for non-manifold meshes or when the formula gives no non-negative integer.
- watertight: no boundary edges and no edge with more than two faces.
- oriented: no directed edge used twice (every shared edge crossed once in each direction).
- volume: signed enclosed volume; None unless watertight and oriented (otherwise meaningless).
- outward: oriented, watertight and every piece encloses a positive volume.
- usable: closed, manifold, oriented, one component, genus 0 (what spherical
  parameterization needs).
"""

from __future__ import annotations

import numpy as np

from ..errors import MeshTopologyError
from . import measure, topology
from .repair import coincident_representatives, duplicate_faces, referenced, zero_area_faces
from .repair import repair as _repair


def _plural(k, word, plural=None):
    return f"{k} {word if k == 1 else (plural or word + 's')}"


def _topology(F, n) -> dict:
    """The index-only part of the report, with the raw arrays that messages need."""
    F = np.asarray(F, dtype=np.int64)
    t = topology.edge_table(F)
    used = referenced(F, n)
    ncomp, comp = topology.face_components(F, t)
    nm_vertices = topology.nonmanifold_vertices(F, t)
    nb = int((t.count == 1).sum())
    n_nm_edges = int((t.count > 2).sum())
    loops = topology.boundary_loops(F, t) if nb else 0
    euler = int(used.sum()) - len(t.E) + len(F)
    manifold = n_nm_edges == 0 and len(nm_vertices) == 0
    genus = None
    if manifold:
        g2 = 2 * ncomp - euler - loops
        if g2 >= 0 and g2 % 2 == 0:
            genus = g2 // 2
    return {
        "table": t,
        "used": used,
        "comp": comp,
        "components": ncomp,
        "boundary_edges": nb,
        "boundary_loops": loops,
        "nonmanifold_edges": n_nm_edges,
        "nm_vertices": nm_vertices,
        "nm_edges": t.E[t.count > 2][:3],
        "manifold": manifold,
        "oriented": topology.is_oriented(F, t),
        "euler": euler,
        "genus": genus,
        "watertight": nb == 0 and n_nm_edges == 0,
    }


def _open_text(nb, loops):
    return f"{_plural(nb, 'boundary edge')} in {_plural(loops, 'loop')}"


def _nm_vertex_text(nm):
    if len(nm) == 1:
        return f"non-manifold vertex {int(nm[0])}"
    first = ", ".join(str(int(i)) for i in nm[:3])
    return f"{len(nm)} non-manifold vertices (first: {first})"


def inspect(V, F) -> dict:
    """Report (a JSON-serializable dict) on what mesh V (n, 3), F (m, 3) is; see the module
    docstring for the definitions. "problems" lists short strings, empty when nothing is wrong."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    top = _topology(F, len(V))
    used = top["used"]
    lo, hi = measure.bounding_box(V if used.all() or not used.any() else V[used])
    cross = measure.face_cross(V, F)
    area = float(0.5 * np.linalg.norm(cross, axis=1).sum())
    volume = None
    outward = False
    if top["watertight"] and top["oriented"]:
        fv = measure.face_volumes(V, F, cross)
        volume = float(fv.sum())
        piece_volume = np.bincount(top["comp"], weights=fv, minlength=top["components"])
        outward = bool(top["oriented"] and (piece_volume > 0).all())
    coincident = int((coincident_representatives(V, used) != np.arange(len(V))).sum())
    zero = int(zero_area_faces(V, F, cross).sum())
    dup = int(duplicate_faces(F).sum())
    unref = int((~used).sum())
    usable = bool(
        top["watertight"]
        and top["manifold"]
        and top["oriented"]
        and top["components"] == 1
        and top["genus"] == 0
    )

    problems = []
    if top["boundary_edges"]:
        problems.append("open: " + _open_text(top["boundary_edges"], top["boundary_loops"]))
    if top["nonmanifold_edges"]:
        problems.append(_plural(top["nonmanifold_edges"], "non-manifold edge") + " (more than two faces)")
    if len(top["nm_vertices"]):
        problems.append(_nm_vertex_text(top["nm_vertices"]))
    if top["components"] > 1:
        problems.append(f"{top['components']} components")
    if top["genus"] not in (None, 0):
        problems.append(f"genus {top['genus']}")
    if not top["oriented"]:
        problems.append("inconsistent orientation")
    elif top["watertight"] and not outward:
        problems.append("inside out (negative volume)")
    if coincident:
        problems.append(f"{_plural(coincident, 'coincident vertex', 'coincident vertices')} (unwelded)")
    if zero:
        problems.append(_plural(zero, "zero-area face"))
    if dup:
        problems.append(_plural(dup, "duplicate face"))
    if unref:
        problems.append(_plural(unref, "unreferenced vertex", "unreferenced vertices"))

    return {
        "vertices": len(V),
        "faces": len(F),
        "bounding_box": {"min": [float(x) for x in lo], "max": [float(x) for x in hi]},
        "area": area,
        "volume": volume,
        "components": top["components"],
        "boundary_edges": top["boundary_edges"],
        "boundary_loops": top["boundary_loops"],
        "nonmanifold_edges": top["nonmanifold_edges"],
        "nonmanifold_vertices": len(top["nm_vertices"]),
        "manifold": top["manifold"],
        "oriented": top["oriented"],
        "outward": outward,
        "euler": top["euler"],
        "genus": top["genus"],
        "watertight": top["watertight"],
        "coincident_vertices": coincident,
        "zero_area_faces": zero,
        "duplicate_faces": dup,
        "unreferenced_vertices": unref,
        "usable": usable,
        "problems": problems,
    }


def inspect_file(path, repair: bool = False) -> dict:
    """Read a mesh file and inspect it; with repair=True apply `repair.repair` first and list what
    it changed under "repairs". The first key is "file"."""
    from .io import read

    V, F = read(path)
    changes = None
    if repair:
        V, F, changes = _repair(V, F)
    report = {"file": str(path), **inspect(V, F)}
    if changes is not None:
        report["repairs"] = changes
    return report


# Problems that `repair` removes; anything else needs work outside multimorph.
_FIXABLE = ("coincident vertex", "coincident vertices", "zero-area face", "duplicate face",
            "unreferenced vertex", "unreferenced vertices", "inconsistent orientation", "inside out")


def _fixable(problem: str) -> bool:
    return any(word in problem for word in _FIXABLE)


def _advice(report) -> list[str]:
    """What to do, for an unusable mesh: one phrase per kind of defect."""
    todo = []
    blockers = [p for p in report["problems"] if _blocks(p)]
    fixable = [p for p in report["problems"] if _fixable(p)]
    if blockers and all(_fixable(p) for p in blockers):
        todo.append("try --repair")
    elif report["coincident_vertices"]:
        todo.append("try --repair first (welding the coincident vertices may close seams), then check again")
    elif report["duplicate_faces"] or report["zero_area_faces"]:
        todo.append("try --repair first (removing duplicate and zero-area faces may fix edges), then check again")
    if report["boundary_edges"]:
        todo.append("fill the holes first")
    if report["nonmanifold_edges"] or report["nonmanifold_vertices"]:
        todo.append("split the non-manifold edges/vertices")
    if report["components"] > 1:
        todo.append("keep one piece or join the pieces")
    if report["genus"] not in (None, 0):
        todo.append("a genus-0 (sphere-like) mesh is needed: close or cut the handles")
    rest = [p for p in fixable if not _blocks(p)]
    if rest and not todo[0].startswith("try --repair"):
        todo.append("--repair also removes: " + ", ".join(rest))
    return todo


def _blocks(problem: str) -> bool:
    """Whether a problem alone makes a mesh unusable for spherical parameterization."""
    return not _fixable(problem) or "orientation" in problem


def format_report(report) -> str:
    """Readable multi-line text for the terminal from an `inspect` / `inspect_file` report."""
    r = report
    lines = []
    if "file" in r:
        lines.append(r["file"])
    lines.append(f"  vertices    {r['vertices']}   faces {r['faces']}")
    lo, hi = r["bounding_box"]["min"], r["bounding_box"]["max"]
    size = [b - a for a, b in zip(lo, hi)]
    lines.append(
        "  bounds      min (" + ", ".join(f"{x:.6g}" for x in lo) + ")  max ("
        + ", ".join(f"{x:.6g}" for x in hi) + ")  size (" + ", ".join(f"{x:.6g}" for x in size) + ")"
    )
    volume = "n/a (not closed and consistently oriented)" if r["volume"] is None else f"{r['volume']:.6g}"
    lines.append(f"  area        {r['area']:.6g}   volume {volume}")
    genus = "undefined" if r["genus"] is None else str(r["genus"])
    lines.append(
        f"  topology    {_plural(r['components'], 'component')}, euler {r['euler']}, genus {genus}, "
        f"{'closed' if r['boundary_edges'] == 0 else 'open'}, "
        f"{'manifold' if r['manifold'] else 'non-manifold'}, "
        f"{'consistently' if r['oriented'] else 'inconsistently'} oriented"
        + (", outward" if r["outward"] else "")
    )
    if r.get("repairs") is not None:
        lines.append("  repairs     " + ("; ".join(r["repairs"]) if r["repairs"] else "none needed"))
    if r["problems"]:
        lines.append("  problems    " + "; ".join(r["problems"]))
    if r["usable"]:
        lines.append("  verdict     usable for spherical parameterization")
        if r["problems"]:
            lines.append("  to do       optional: --repair removes the listed problems")
    else:
        blockers = [p for p in r["problems"] if _blocks(p)] or r["problems"]
        lines.append("  verdict     not usable: " + ", ".join(blockers))
        lines.append("  to do       " + "; ".join(_advice(r)))
    return "\n".join(lines)


def require_sphere_topology(V, F, name="mesh") -> None:
    """Raise MeshTopologyError (one line naming `name`, the defect and what to do) unless V (n, 3),
    F (m, 3) is a closed, manifold, consistently oriented, connected genus-0 mesh."""
    F = np.asarray(F, dtype=np.int64)
    if topology.is_sphere(F):  # the usual case, decided without the full report
        return
    top = _topology(F, len(V))
    others = []
    if top["components"] > 1:
        others.append(f"{top['components']} pieces")
    if not top["manifold"]:
        others.append("non-manifold")
    if top["boundary_edges"]:
        coincident = int((coincident_representatives(V, top["used"]) != np.arange(len(V))).sum())
        extra = f"; also {', '.join(others)}" if others else ""
        fix = "fill the holes first"
        if coincident:
            fix = f"weld its {coincident} coincident vertices (multimorph repair), then fill the holes"
        raise MeshTopologyError(
            f"{name}: the mesh is open ({_open_text(top['boundary_edges'], top['boundary_loops'])}{extra}); "
            f"a closed genus-0 mesh is needed: {fix}"
        )
    if top["nonmanifold_edges"]:
        a, b = (int(x) for x in top["nm_edges"][0])
        dup = int(duplicate_faces(F).sum())
        fix = (f"remove the {_plural(dup, 'duplicate face')} (multimorph repair)" if dup
               else "remove the extra faces or split the edges")
        raise MeshTopologyError(
            f"{name}: the mesh has {_plural(top['nonmanifold_edges'], 'non-manifold edge')} "
            f"(more than two faces on an edge, first: {a}-{b}); a manifold mesh is needed: {fix}"
        )
    if len(top["nm_vertices"]):
        nm = top["nm_vertices"]
        if len(nm) == 1:
            what = f"a non-manifold vertex (vertex {int(nm[0])}, where separate fans of faces meet)"
        else:
            first = ", ".join(str(int(i)) for i in nm[:3])
            what = f"{len(nm)} non-manifold vertices (where separate fans of faces meet; first: {first})"
        raise MeshTopologyError(
            f"{name}: the mesh has {what}; a manifold mesh is needed: split each such vertex into one per fan"
        )
    if top["components"] > 1:
        raise MeshTopologyError(
            f"{name}: the mesh is in {top['components']} pieces; one connected mesh is needed: "
            "keep one piece or join them"
        )
    if top["genus"] != 0:
        genus = "an undefined genus" if top["genus"] is None else f"genus {top['genus']}"
        raise MeshTopologyError(
            f"{name}: the mesh has {genus}; a genus-0 (sphere-like) mesh is needed: "
            "close or cut the handles"
        )
    if not top["oriented"]:
        raise MeshTopologyError(
            f"{name}: the faces are not consistently oriented; run `multimorph repair` "
            "(or info --repair) to make the winding consistent"
        )
