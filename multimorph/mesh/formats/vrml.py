"""VRML 97 (`#VRML V2.0 utf8`, also gzip-compressed), with the VRML 1.0 basics.

Reading collects every IndexedFaceSet (`coord Coordinate { point [...] }`, `coordIndex [...]`,
polygons fan-triangulated, `ccw FALSE` honoured) under any nesting of Transform (translation,
rotation, scale, scaleOrientation, center), Group, Anchor, Billboard, Collision, Switch
(whichChoice), LOD (first level) and Shape, and merges them into one mesh. DEF/USE instance nodes
(a shared Coordinate, or whole subtrees). PROTO, EXTERNPROTO and ROUTE statements are skipped;
geometry inside PROTO instances and Inline files is not read. For VRML 1.0 files, Separator / Group
state, Coordinate3, ShapeHints vertexOrdering, and Transform / Translation / Rotation / Scale /
MatrixTransform nodes are followed.

Number arrays (`[ ... ]` starting with a number) are converted in one numpy call, so large files
cost little Python work. A transform with a negative determinant mirrors; its faces are flipped
to stay counter-clockwise.

The writer emits one Shape with an IndexedFaceSet, coordinates with %.17g (exact round trips);
given corner normals, also a Normal node with a normalIndex (normals are not read back).
"""

from __future__ import annotations

import gzip
import re
import zlib

import numpy as np

from ...errors import MeshFormatError
from ..normals import indexed_normals

EXTENSIONS = (".wrl",)
NORMALS = "indexed"  # see formats/__init__.py

_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')
_TOKEN = re.compile(r'[\s,]*(?:("(?:[^"\\]|\\.)*")|([{}\[\]])|([^\s,{}\[\]"]+))')
_SPACE = re.compile(r"[\s,]*")
_STATEMENTS = ("ROUTE", "PROTO", "EXTERNPROTO")
_NUMBER_START = set("+-.0123456789")
_MAX_DEPTH = 150  # nesting levels of nodes; deeper files are hostile, not models
_MAX_VISITS = 1_000_000  # node instances after DEF/USE expansion


class _Node:
    __slots__ = ("type", "fields", "children")

    def __init__(self, type_: str):
        self.type = type_
        self.fields: dict = {}  # name -> _Node | None | list (nodes and tokens) | ndarray | [str]
        self.children: list = []  # VRML 1.0: nodes written directly inside the braces


class _Parser:
    def __init__(self, path, text: str, start: int):
        self.path, self.text, self.pos = path, text, start
        self.buf: list[tuple[str, int]] = []  # look-ahead tokens and where each ends
        self.defs: dict[str, _Node] = {}
        self.depth = 0

    def fail(self, message, at=None):
        line = self.text.count("\n", 0, self.pos if at is None else at) + 1
        raise MeshFormatError(f"{self.path}: line {line}: {message}")

    # tokens ----------------------------------------------------------------------------------
    def peek(self, k: int = 1):
        while len(self.buf) < k:
            end = self.buf[-1][1] if self.buf else self.pos
            m = _TOKEN.match(self.text, end)
            if m is None:
                if _SPACE.match(self.text, end).end() < len(self.text):
                    self.fail("a string is never closed with '\"'", end)
                return None
            self.buf.append((m.group(m.lastindex), m.end()))
        return self.buf[k - 1][0]

    def next(self):
        tok = self.peek()
        if tok is not None:
            self.pos = self.buf.pop(0)[1]
        return tok

    def word(self, after):
        tok = self.next()
        if tok is None or tok[0] in '{}[]"':
            self.fail(f"expected a name after '{after}', found {tok or 'the end of the file'}")
        return tok

    def expect(self, want, what):
        tok = self.next()
        if tok != want:
            self.fail(f"expected '{want}' {what}, found {repr(tok) if tok else 'the end of the file'}")

    def is_node_start(self, tok) -> bool:
        return tok in ("DEF", "USE") or (tok is not None and tok[0] not in '{}[]"' and self.peek(2) == "{")

    # structure -------------------------------------------------------------------------------
    def statements(self) -> list:
        nodes = []
        while (tok := self.peek()) is not None:
            if tok in _STATEMENTS:
                self.skip_statement(self.next())
            elif tok == "NULL":
                self.next()
            else:
                nodes.append(self.node())
        return nodes

    def node(self):
        at = self.pos
        tok = self.next()
        if tok == "NULL":
            return None
        if tok == "USE":
            name = self.word("USE")
            if name not in self.defs:
                self.fail(f"USE {name} before any DEF {name}")
            return self.defs[name]
        name = None
        if tok == "DEF":
            name = self.word("DEF")
            tok = self.next()
        if tok is None or tok[0] in '{}[]"':
            self.fail(f"expected a node, found {repr(tok) if tok else 'the end of the file'}")
        self.expect("{", f"after node type '{tok}'")
        self.depth += 1
        if self.depth > _MAX_DEPTH:
            self.fail(f"nodes nested more than {_MAX_DEPTH} levels deep")
        node = _Node(tok)
        while True:
            tok = self.peek()
            if tok is None:
                self.fail(f"node '{node.type}' is never closed with '}}'", at)
            if tok == "}":
                self.next()
                break
            if tok in _STATEMENTS:
                self.skip_statement(self.next())
            elif self.is_node_start(tok):
                node.children.append(self.node())
            elif tok[0] in '{}[]"':
                self.fail(f"unexpected {tok[:20]!r} inside node '{node.type}' (a field name was expected)")
            else:
                self.next()
                node.fields[tok] = self.value(tok)
        self.depth -= 1
        if name is not None:  # defined after its body, so a node cannot USE itself
            self.defs[name] = node
        return node

    def value(self, field):
        tok = self.peek()
        if tok == "[":
            self.next()
            return self.array(field)
        if tok == "NULL" or self.is_node_start(tok):
            return self.node()
        values = []
        while True:
            tok = self.peek()
            if tok is None or tok in "{}[]" or tok in ("DEF", "USE", "NULL") or tok in _STATEMENTS:
                break
            if tok[0] != '"' and (tok[0].islower() or tok[0] == "_" or self.peek(2) == "{"):
                break  # the next field name, or a VRML 1.0 child node
            values.append(self.next())
        if not values:
            self.fail(f"field '{field}' has no value")
        try:
            return np.array([float(v) for v in values])
        except ValueError:
            return values

    def array(self, field):
        """The contents of [ ... ] after the '['; number arrays are read in bulk."""
        self.buf.clear()
        start = _SPACE.match(self.text, self.pos).end()
        if start < len(self.text) and (self.text[start] in _NUMBER_START or self.text[start] == "]"):
            end = self.text.find("]", start)
            if end < 0:
                self.fail(f"the list of field '{field}' is never closed with ']'")
            self.pos = end + 1
            return self.numbers(self.text[start:end], field, start)
        items = []
        while True:
            tok = self.peek()
            if tok is None:
                self.fail(f"the list of field '{field}' is never closed with ']'")
            if tok == "]":
                self.next()
                return items
            if tok == "NULL" or self.is_node_start(tok):
                items.append(self.node())
            elif tok in "{}[":
                self.fail(f"unexpected '{tok}' in the list of field '{field}'")
            else:
                items.append(self.next())

    def numbers(self, chunk: str, field, at) -> np.ndarray:
        if not chunk.strip(" \t\r\n,"):  # np.fromstring reads a blank string as [-1.]
            return np.empty(0)
        chunk = chunk.replace(",", " ")
        for dtype in (np.int64, np.float64) if field.endswith("Index") else (np.float64,):
            try:
                return np.fromstring(chunk, dtype=dtype, sep=" ")
            except ValueError:
                pass
        out = []
        for word in chunk.replace(",", " ").split():
            try:
                out.append(float(int(word, 16)) if word.lower().startswith(("0x", "-0x")) else float(word))
            except ValueError:
                self.fail(f"'{word[:30]}' in the list of field '{field}' is not a number", at)
        return np.array(out)

    def skip_statement(self, keyword):
        if keyword == "ROUTE":
            for _ in range(3):  # from.field TO to.field
                self.word("ROUTE")
            return
        self.word(keyword)  # the prototype's name
        self.expect("[", f"after {keyword} name")
        self.skip_balanced("[", "]")
        if keyword == "PROTO":
            self.expect("{", "to open the PROTO body")
            self.skip_balanced("{", "}")
        elif self.peek() == "[":  # EXTERNPROTO url list
            self.next()
            self.skip_balanced("[", "]")
        else:
            self.next()

    def skip_balanced(self, open_, close):
        depth = 1
        while depth:
            tok = self.next()
            if tok is None:
                self.fail(f"'{open_}' is never closed with '{close}'")
            depth += (tok == open_) - (tok == close)


def _rotation(r) -> np.ndarray:
    """3x3 matrix of a VRML axis-angle rotation (x, y, z, angle in radians)."""
    axis, angle = np.asarray(r[:3], dtype=np.float64), float(r[3])
    norm = np.linalg.norm(axis)
    if norm == 0 or angle == 0:
        return np.eye(3)
    x, y, z = axis / norm
    c, s, t = np.cos(angle), np.sin(angle), 1 - np.cos(angle)
    return np.array([
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ])


def _affine(A=None, t=None) -> np.ndarray:
    M = np.eye(4)
    if A is not None:
        M[:3, :3] = A
    if t is not None:
        M[:3, 3] = t
    return M


class _Collector:
    def __init__(self, path, version: int):
        self.path, self.v1 = path, version == 1
        self.V, self.F, self.count, self.visits, self.shapes = [], [], 0, 0, 0
        self.shared = {}  # (id of the points' owner, transform) -> (vertex offset, owner)

    def fail(self, message):
        raise MeshFormatError(f"{self.path}: {message}")

    def vec(self, node, name, default, n):
        value = node.fields.get(name)
        if value is None:
            return np.asarray(default, dtype=np.float64)
        if not isinstance(value, np.ndarray) or len(value) != n:
            self.fail(f"{node.type}: field '{name}' must be {n} numbers")
        return value

    def transform(self, node, scale_field) -> np.ndarray:
        """Transform = T C R SR S SR^-1 C^-1, as the VRML spec composes it."""
        t = self.vec(node, "translation", (0, 0, 0), 3)
        c = self.vec(node, "center", (0, 0, 0), 3)
        R = _rotation(self.vec(node, "rotation", (0, 0, 1, 0), 4))
        SR = _rotation(self.vec(node, "scaleOrientation", (0, 0, 1, 0), 4))
        S = np.diag(self.vec(node, scale_field, (1, 1, 1), 3))
        return _affine(None, t + c) @ _affine(R @ SR @ S @ SR.T) @ _affine(None, -c)

    def flag(self, node, name, default: bool) -> bool:
        value = node.fields.get(name)
        return default if not isinstance(value, list) or not value else value[0] != "FALSE"

    def nodes(self, value) -> list:
        if isinstance(value, _Node):
            return [value]
        return [v for v in value if isinstance(v, _Node)] if isinstance(value, list) else []

    def visit(self, node, st: dict):
        if node is None:
            return
        self.visits += 1
        if self.visits > _MAX_VISITS:
            self.fail(f"more than {_MAX_VISITS} node instances after DEF/USE expansion")
        kind, fields = node.type, node.fields
        if self.v1 and self.visit_v1(node, st):
            return
        if kind == "Transform":
            inner = dict(st, M=st["M"] @ self.transform(node, "scale"))
            for child in self.nodes(fields.get("children")) + node.children:
                self.visit(child, inner)
        elif kind == "Shape":
            for geometry in self.nodes(fields.get("geometry")):
                self.visit(geometry, st)
        elif kind == "IndexedFaceSet":
            self.face_set(node, st)
        elif kind == "Switch":
            choice = fields.get("whichChoice")
            options = self.nodes(fields.get("choice")) or node.children
            k = int(choice[0]) if isinstance(choice, np.ndarray) and len(choice) and np.isfinite(choice[0]) else -1
            if 0 <= k < len(options):
                self.visit(options[k], dict(st))
        elif kind == "LOD":
            levels = self.nodes(fields.get("level")) or node.children
            if levels:
                self.visit(levels[0], dict(st))
        else:  # Group, Anchor, Billboard, Collision, and unknown grouping nodes
            inner = dict(st)
            for child in self.nodes(fields.get("children")) + node.children:
                self.visit(child, inner)

    def visit_v1(self, node, st) -> bool:
        """VRML 1.0 nodes act on a state that flows to later siblings; True if handled here."""
        kind, fields = node.type, node.fields
        if kind in ("Separator", "TransformSeparator"):
            inner = dict(st)
            for child in node.children:
                self.visit(child, inner)
            if kind == "TransformSeparator":  # keeps everything but the transform
                st.update(inner, M=st["M"])
        elif kind in ("Group", "WWWAnchor"):
            for child in node.children:
                self.visit(child, st)
        elif kind == "Coordinate3":
            st["coords"] = self.points(node)
        elif kind == "ShapeHints":
            ordering = fields.get("vertexOrdering")
            if isinstance(ordering, list) and ordering:
                st["ccw"] = ordering[0] != "CLOCKWISE"
        elif kind == "Transform":
            st["M"] = st["M"] @ self.transform(node, "scaleFactor")
        elif kind == "Translation":
            st["M"] = st["M"] @ _affine(None, self.vec(node, "translation", (0, 0, 0), 3))
        elif kind == "Rotation":
            st["M"] = st["M"] @ _affine(_rotation(self.vec(node, "rotation", (0, 0, 1, 0), 4)))
        elif kind == "Scale":
            st["M"] = st["M"] @ _affine(np.diag(self.vec(node, "scaleFactor", (1, 1, 1), 3)))
        elif kind == "MatrixTransform":
            # VRML 1.0 matrices act on row vectors (p' = p M): transpose for column vectors
            st["M"] = st["M"] @ self.vec(node, "matrix", np.eye(4).ravel(), 16).reshape(4, 4).T
        else:
            return False
        return True

    def points(self, coord_node) -> np.ndarray:
        point = coord_node.fields.get("point")
        if point is None:
            return np.empty((0, 3))
        if not isinstance(point, np.ndarray) or len(point) % 3:
            size = len(point) if isinstance(point, np.ndarray) else "non-numeric"
            self.fail(f"{coord_node.type}: 'point' holds {size} numbers, not a whole number of x y z triples")
        return point.reshape(-1, 3)

    def face_set(self, node, st):
        self.shapes += 1
        where = f"IndexedFaceSet #{self.shapes}"
        if self.v1:
            P, ccw = st.get("coords"), st.get("ccw", True)
            owner = P
        else:
            coords = self.nodes(node.fields.get("coord"))
            P = self.points(coords[0]) if coords else None
            ccw = self.flag(node, "ccw", True)
            owner = coords[0] if coords else None
        index = node.fields.get("coordIndex")
        if index is None:
            return
        if not isinstance(index, np.ndarray) or (
            index.dtype.kind == "f" and index.size and not np.array_equal(index, np.round(index))
        ):
            self.fail(f"{where}: coordIndex must be a list of integers")
        T = polygon_triangles(index.astype(np.int64))
        if len(T) == 0:
            return
        if P is None:
            self.fail(f"{where} has a coordIndex but no Coordinate points")
        bad = (T < 0) | (T >= len(P))
        if bad.any():
            self.fail(
                f"{where}: coordIndex refers to point {int(T[bad][0])}, but its Coordinate has {len(P)} points "
                f"(indices 0..{len(P) - 1}; -1 ends a polygon)"
            )
        M = st["M"]
        mirror = np.linalg.det(M[:3, :3]) < 0
        if mirror == ccw:  # flip when exactly one of "mirrored" and "listed clockwise" holds
            T = T[:, ::-1]
        # face sets sharing one Coordinate (DEF/USE) under one transform share its vertices,
        # so a model split into shapes by material stays one connected surface
        key = (id(owner), M.tobytes())
        if key not in self.shared:
            self.shared[key] = (self.count, owner)  # holding the owner keeps its id unique
            self.V.append(P if np.array_equal(M, np.eye(4)) else P @ M[:3, :3].T + M[:3, 3])
            self.count += len(P)
        self.F.append(T + self.shared[key][0])


def polygon_triangles(flat: np.ndarray) -> np.ndarray:
    """Fan-triangulate polygons listed as vertex indices with -1 after each (the last -1 may be
    missing): flat (k,) int64 -> (m, 3), in order. Polygons of fewer than 3 corners give nothing."""
    if len(flat) == 0:
        return np.empty((0, 3), dtype=np.int64)
    if flat[-1] != -1:
        flat = np.append(flat, -1)
    at = np.arange(len(flat))
    sep = flat == -1
    start = np.maximum.accumulate(np.where(sep, at + 1, 0))
    i = np.flatnonzero(~sep & (at - start >= 2))
    return np.stack([flat[start[i]], flat[i - 1], flat[i]], axis=1)


def _strip_comments(text: str) -> str:
    """Replace each '#' comment by a space, leaving '#' inside strings alone; jumps from one '#' or '"'
    to the next with str.find, so a big file with few comments costs little."""
    out, i, n = [], 0, len(text)
    while True:
        hash_, quote = text.find("#", i), text.find('"', i)
        if hash_ < 0 and quote < 0:
            out.append(text[i:])
            return "".join(out)
        if quote < 0 or 0 <= hash_ < quote:
            ends = [e for e in (text.find("\n", hash_), text.find("\r", hash_)) if e >= 0]
            out += [text[i:hash_], " "]
            i = min(ends) if ends else n
        else:
            m = _STRING.match(text, quote)
            end = m.end() if m else n  # an unclosed string is reported by the tokenizer
            out.append(text[i:end])
            i = end


def read(path):
    with open(path, "rb") as f:
        data = f.read()
    if data[:2] == b"\x1f\x8b":
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError, zlib.error) as exc:
            raise MeshFormatError(f"{path}: corrupt gzip-compressed VRML file ({exc})") from None
    text = data.decode("utf-8", errors="replace")
    header = re.match(r"\ufeff?#VRML V(1\.0|2\.0)", text)
    if header is None:
        first = text[:40].splitlines()[0] if text.strip() else ""
        raise MeshFormatError(f"{path}: not a VRML file: the first line must be '#VRML V2.0 utf8', not '{first}'")
    version = 1 if header.group(1) == "1.0" else 2
    body = text.find("\n")
    body = len(text) if body < 0 else body
    text = text[:body] + _strip_comments(text[body:])
    parser = _Parser(path, text, body)
    roots = parser.statements()
    collector = _Collector(path, version)
    root_state = {"M": np.eye(4), "coords": None, "ccw": True}
    with np.errstate(invalid="ignore", over="ignore"):  # inf/nan points: validation reports them
        for node in roots:
            collector.visit(node, root_state if version == 1 else dict(root_state))
    if not collector.F:
        raise MeshFormatError(f"{path}: no triangles found (no IndexedFaceSet with a polygon of 3 or more corners)")
    return np.concatenate(collector.V), np.concatenate(collector.F)


def write(f, V, F, normals=None):
    """Write V (n, 3) and F (m, 3) as one VRML 97 IndexedFaceSet, coordinates with %.17g. With
    corner normals (m, 3, 3): a Normal node of their distinct values and a normalIndex per corner
    (normalPerVertex TRUE); the coordinates stay as they are."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    # one %-format over the whole array runs the conversion loop in C
    points = ("      %.17g %.17g %.17g,\n" * len(V)) % tuple(V.ravel().tolist())
    faces = ("      %d, %d, %d, -1,\n" * len(F)) % tuple(F.ravel().tolist())
    extra = ""
    if normals is not None:
        U, FN = indexed_normals(normals)
        vectors = ("      %.17g %.17g %.17g,\n" * len(U)) % tuple(U.ravel().tolist())
        index = ("      %d, %d, %d, -1,\n" * len(FN)) % tuple(FN.ravel().tolist())
        extra = (
            f"    normal Normal {{\n      vector [\n{vectors}      ]\n    }}\n"
            f"    normalIndex [\n{index}    ]\n    normalPerVertex TRUE\n"
        )
    f.write(
        (
            "#VRML V2.0 utf8\n# written by multimorph\n"
            "Shape {\n  geometry IndexedFaceSet {\n    coord Coordinate {\n      point [\n"
            f"{points}      ]\n    }}\n    coordIndex [\n{faces}    ]\n{extra}  }}\n}}\n"
        ).encode("ascii")
    )
