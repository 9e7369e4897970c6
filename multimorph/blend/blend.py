"""Blending a compatible set: `blend` for one result, `Blender` to blend one set many times,
`blend_command` for the `multimorph blend` command (weights from CLI-style input, normals, and a
JSON-ready account of what was done)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MeshTopologyError, MultimorphError
from ..mesh.io import write
from ..mesh.normals import corner_normals
from .methods import METHODS, RigidBlender, blend_linear, describe, linear_coefficients
from .weights import coefficients


def _shapes(shapes, F=None, names=None):
    """(names, F, P) from a MorphSet, or from P (N, n, 3) and F (m, 3)."""
    from ..correspond.morphset import MorphSet

    if isinstance(shapes, MorphSet):
        if F is not None and not np.array_equal(np.asarray(F), shapes.F):
            raise MultimorphError("blend: faces given with a morph set differ from its own; pass F=None")
        return shapes.names, shapes.F, shapes.P
    if F is None:
        raise MultimorphError("blend: positions P (N, n, 3) need the shared faces F (m, 3)")
    ms = MorphSet(names if names is not None else [f"shape{i}" for i in range(len(shapes))], F, shapes)
    return ms.names, ms.F, ms.P


class Blender:
    """One compatible set, blended as often as needed. Linear methods are one pass over the
    positions; `rigid` factors its Poisson system on first use and then costs one
    back-substitution per blend.

    shapes: a MorphSet, or positions P (N, n, 3) with faces F (m, 3); solver for rigid:
    "auto" | "cholespy" | "splu".
    """

    def __init__(self, shapes, F=None, names=None, solver="auto"):
        self.names, self.F, self.P = _shapes(shapes, F, names)
        self.solver = solver
        self._rigid = None

    def __len__(self) -> int:
        return len(self.P)

    @property
    def rigid(self) -> RigidBlender:
        """The prefactored rigid state (built on first access)."""
        if self._rigid is None:
            self._rigid = RigidBlender(self.P, self.F, solver=self.solver)
        return self._rigid

    def coefficients(self, weights, method="relative", use_base_weight=False) -> np.ndarray:
        """Coefficients (N,) the blend combines the shapes (or, for rigid, their rotations and
        stretches) with."""
        w = np.asarray(weights, dtype=np.float64).ravel()
        if w.shape != (len(self.P),):
            raise MultimorphError(f"weights: {w.size} given for {len(self.P)} shapes; give one weight per shape")
        return linear_coefficients(w, method, use_base_weight)

    def blend(self, weights, method="relative", use_base_weight=False, out=None) -> np.ndarray:
        """Blended positions V (n, 3) for weights (N,) (see `multimorph.blend.methods`).
        `out` (n, 3) float64 C-contiguous may receive the result of a linear method."""
        if method not in METHODS:
            raise MultimorphError(f"method '{method}': unknown; use one of {', '.join(METHODS)}")
        c = self.coefficients(weights, method, use_base_weight)
        if method == "rigid":
            V = self.rigid.blend(c)
            if out is not None:
                out[...] = V
                return out
            return V
        if out is not None and (out.shape != self.P.shape[1:] or out.dtype != np.float64 or not out.flags.c_contiguous):
            raise MultimorphError(f"blend: out must be a C-contiguous float64 array of shape {self.P.shape[1:]}")
        return blend_linear(self.P, c, out=out)

    __call__ = blend


def blend(shapes, F=None, weights=None, method="relative", use_base_weight=False) -> np.ndarray:
    """Blend a compatible set once: V (n, 3) from a MorphSet (F=None) or P (N, n, 3) and F (m, 3),
    weights (N,), `method` relative | weighted | average | rigid. For many blends of one set use
    `Blender` (rigid then factors once)."""
    if weights is None:
        if method != "average":
            raise MultimorphError("blend: weights are needed (one per shape) unless the method is 'average'")
        weights = np.zeros(len(shapes.P) if hasattr(shapes, "P") else len(shapes))
    return Blender(shapes, F).blend(weights, method=method, use_base_weight=use_base_weight)


@dataclass
class BlendResult:
    """What `blend_command` made: V (n, 3), F (m, 3), corner normals (m, 3, 3), and info, a
    JSON-ready dict (shapes, weight space and input, weights, method, coefficients, counts)."""

    V: np.ndarray
    F: np.ndarray
    normals: np.ndarray
    info: dict


def blend_command(
    shapes,
    weights=None,
    point=None,
    coords="wachspress",
    method="relative",
    use_base_weight=False,
    crease=30.0,
    blender: Blender | None = None,
    output=None,
) -> BlendResult:
    """Everything `multimorph blend` does after reading its inputs. shapes: a MorphSet (or a
    Blender); exactly one of weights ("w1,...,wN", percentages allowed) or point ("x,y" for the
    N-gon with `coords` wachspress | mean-value, "x,y,z" for the tetrahedron of 4 shapes).
    output: a mesh file to write the result to, with its crease-angle normals where the format
    stores normals (multimorph.mesh.io.write)."""
    b = blender if blender is not None else (shapes if isinstance(shapes, Blender) else Blender(shapes))
    N = len(b)
    if N < 1:
        raise MeshTopologyError("blend: the set has no shapes")
    w, info = coefficients(N, weights=weights, point=point, coords=coords, names=b.names)
    V = b.blend(w, method=method, use_base_weight=use_base_weight)
    normals = corner_normals(V, b.F, crease=crease)
    info.update(describe(w, method, use_base_weight, b.names))
    if method == "rigid":
        info["solver"] = b.rigid.solver
    info.update(vertices=int(len(V)), faces=int(len(b.F)), crease_deg=float(crease))
    if output is not None:
        write(output, V, b.F, normals=normals)
        info["output"] = str(output)
    return BlendResult(V=V, F=b.F, normals=normals, info=info)
