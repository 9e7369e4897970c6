"""Stanford PLY: ascii, binary_little_endian and binary_big_endian.

Geometry is `x y z` of element `vertex`, plus the faces of element `face` (list property
`vertex_indices` or `vertex_index`; polygons are fan-triangulated) and/or of element `tristrips`
(list `vertex_indices`; -1 restarts a strip, the winding alternates along a strip, degenerate strip
triangles are dropped). Every other property and element is parsed past and ignored.

Rows are read in runs of identical layout (same list lengths) as numpy structured arrays, so an
all-triangle file costs one `frombuffer`; when list lengths change every few rows, a tight loop
locates the rows and numpy gathers their values.

The writer emits binary little-endian with `double` coordinates (exact round trips) and
`uchar` count + `int` indices. Given corner normals it adds `double nx ny nz` to each vertex; PLY
has one normal per vertex, so vertices are split where their corners' normals differ (a cube's
8 corners become 24 vertices) and the file reads back with those extra, coincident vertices.
"""

from __future__ import annotations

import mmap
import re
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ...errors import MeshFormatError
from ..normals import split_vertices
from .polygons import fan_triangulate, strip_triangles

EXTENSIONS = (".ply",)
NORMALS = "per vertex"  # see formats/__init__.py

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_ENCODINGS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_MAX_HEADER = 1 << 20  # a header longer than 1 MiB is not a PLY header
_END_HEADER = re.compile(rb"(?:^|\n)end_header[ \t]*(\r\n|\n|\r)")
_FACE_LISTS = ("vertex_indices", "vertex_index")


@dataclass
class _Property:
    name: str
    type: str  # numpy type code without byte order; the item type for lists
    count_type: str | None = None  # None for a scalar property


class _Ragged(NamedTuple):
    """List values of rows with differing lengths: counts (rows,), values (counts.sum(),) in row order."""

    counts: np.ndarray
    values: np.ndarray


def _one_list(elem) -> int | None:
    """Index of the only list property of an element, or None."""
    lists = [k for k, p in enumerate(elem.props) if p.count_type is not None]
    return lists[0] if len(lists) == 1 else None


def _within(counts: np.ndarray) -> np.ndarray:
    """Position of each value inside its row, for ragged rows of these lengths."""
    return np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)


@dataclass
class _Element:
    name: str
    count: int
    props: list[_Property] = field(default_factory=list)


def _header(path, data: bytes):
    """Parse the header: (encoding, [_Element], byte offset of the body)."""
    if not re.match(rb"ply[ \t]*\r?\n", data[:16]):
        raise MeshFormatError(f"{path}: not a PLY file (it must begin with the line 'ply')")
    end = _END_HEADER.search(data, 0, _MAX_HEADER)
    if end is None:
        raise MeshFormatError(f"{path}: PLY header has no 'end_header' line (truncated or not a PLY file)")
    encoding = None
    elements: list[_Element] = []
    lines = data[: end.start() + 1].decode("ascii", errors="replace").splitlines()
    for lineno, line in enumerate(lines[1:], 2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        key = words[0]
        where = f"{path}: header line {lineno} '{line.strip()}'"
        if key == "format":
            if len(words) != 3:
                raise MeshFormatError(f"{where}: expected 'format <encoding> 1.0'")
            if words[1] not in _ENCODINGS:
                raise MeshFormatError(
                    f"{where}: unknown format '{words[1]}' (expected ascii, binary_little_endian or binary_big_endian)"
                )
            encoding = words[1]
        elif key == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise MeshFormatError(f"{where}: expected 'element <name> <count>' with a non-negative integer count")
            elements.append(_Element(words[1], int(words[2])))
        elif key == "property":
            if not elements:
                raise MeshFormatError(f"{where}: property before any element")
            if len(words) == 3 and words[1] in _TYPES:
                elements[-1].props.append(_Property(words[2], _TYPES[words[1]]))
            elif len(words) == 5 and words[1] == "list" and words[2] in _TYPES and words[3] in _TYPES:
                if _TYPES[words[2]][0] not in "iu":
                    raise MeshFormatError(f"{where}: a list count must have an integer type, not '{words[2]}'")
                elements[-1].props.append(_Property(words[4], _TYPES[words[3]], _TYPES[words[2]]))
            else:
                known = ", ".join(sorted(_TYPES))
                raise MeshFormatError(
                    f"{where}: expected 'property <type> <name>' or 'property list <type> <type> <name>' "
                    f"with types among {known}"
                )
        else:
            raise MeshFormatError(f"{where}: unknown header keyword '{key}'")
    if encoding is None:
        raise MeshFormatError(f"{path}: PLY header has no 'format' line")
    return encoding, elements, end.end()


class _Binary:
    """Rows of a binary body: positions are byte offsets into `data`."""

    def __init__(self, path, data: bytes, pos: int, order: str):
        self.path, self.data, self.pos, self.order = path, data, pos, order

    def remaining(self) -> int:
        return len(self.data) - self.pos

    def min_row(self, elem: _Element) -> int:
        return sum(np.dtype(p.count_type or p.type).itemsize for p in elem.props)

    def layout(self, elem: _Element, row: int):
        """Structured dtype of the row starting at self.pos, read from its list counts."""
        fields, p, data = [], self.pos, self.data
        for k, prop in enumerate(elem.props):
            if prop.count_type is None:
                fields.append((f"s{k}", self.order + prop.type))
                p += np.dtype(prop.type).itemsize
                continue
            ct = np.dtype(self.order + prop.count_type)
            if p + ct.itemsize > len(data):
                raise self.truncated(elem, row)
            c = int(np.frombuffer(data, ct, 1, p)[0])
            if c < 0:
                raise MeshFormatError(
                    f"{self.path}: element '{elem.name}' row {row}: list '{prop.name}' has a negative length {c}"
                )
            p += ct.itemsize + c * np.dtype(prop.type).itemsize
            fields.append((f"n{k}", ct))
            if c:
                fields.append((f"l{k}", self.order + prop.type, (c,)))
        if p > len(data):
            raise self.truncated(elem, row)
        return np.dtype(fields)

    def block(self, dtype: np.dtype, k: int):
        k = min(k, self.remaining() // dtype.itemsize)
        out = np.frombuffer(self.data, dtype, k, self.pos)
        return {name: out[name] for name in dtype.names}

    def advance(self, dtype: np.dtype, rows: int):
        self.pos += rows * dtype.itemsize

    def scan(self, elem: _Element, row: int) -> dict:
        """Rows `row`.. of an element with one list property, whatever their list lengths: a tight
        Python loop finds where each row starts, numpy gathers the values."""
        size = lambda t: np.dtype(t).itemsize  # noqa: E731
        L = _one_list(elem)
        prop = elem.props[L]
        a = sum(size(p.type) for p in elem.props[:L])
        b = sum(size(p.type) for p in elem.props[L + 1 :])
        ct = np.dtype(self.order + prop.count_type)
        cs, isz, signed = ct.itemsize, size(prop.type), ct.kind == "i"
        byteorder = "little" if self.order == "<" else "big"
        data, n, q = self.data, len(self.data), self.pos
        starts, counts = [], []
        for r in range(row, elem.count):
            at = q + a
            if at + cs > n:
                raise self.truncated(elem, r)
            c = data[at] if cs == 1 and not signed else int.from_bytes(data[at : at + cs], byteorder, signed=signed)
            if c < 0:
                raise MeshFormatError(
                    f"{self.path}: element '{elem.name}' row {r}: list '{prop.name}' has a negative length {c}"
                )
            starts.append(q)
            counts.append(c)
            q = at + cs + c * isz + b
        if q > n:
            raise self.truncated(elem, elem.count - 1)
        starts, counts = np.array(starts, dtype=np.int64), np.array(counts, dtype=np.int64)
        u8 = np.frombuffer(data, np.uint8)

        def gather(offsets, t):
            dt = np.dtype(self.order + t)
            return u8[offsets[:, None] + np.arange(dt.itemsize)].view(dt)[:, 0]

        out, off = {}, starts
        for p in elem.props[:L]:
            out[p.name], off = gather(off, p.type), off + size(p.type)
        first = off + cs
        out[prop.name] = _Ragged(counts, gather(np.repeat(first, counts) + _within(counts) * isz, prop.type))
        off = first + counts * isz
        for p in elem.props[L + 1 :]:
            out[p.name], off = gather(off, p.type), off + size(p.type)
        self.pos = q
        return out

    def xyz(self, elem: _Element) -> np.ndarray:
        """Coordinates (count, 3) float64 of a vertex element made of scalar properties only."""
        dtype = self.layout(elem, 0)
        if elem.count * dtype.itemsize > self.remaining():
            raise self.truncated(elem, self.remaining() // dtype.itemsize)
        keys = [f"s{k}" for a in "xyz" for k, p in enumerate(elem.props) if p.name == a][:3]
        (tx, ox), (ty, oy), (tz, oz) = (dtype.fields[k][:2] for k in keys)
        if tx == ty == tz and oy == ox + tx.itemsize and oz == oy + tx.itemsize:
            # x, y, z side by side: one strided (count, 3) view, converted in one pass
            view = np.ndarray((elem.count, 3), tx, self.data, self.pos + ox, (dtype.itemsize, tx.itemsize))
            V = view.astype(np.float64)
        else:
            rows = np.frombuffer(self.data, dtype, elem.count, self.pos)
            V = np.empty((elem.count, 3), dtype=np.float64)
            for j, k in enumerate(keys):
                V[:, j] = rows[k]
        self.pos += elem.count * dtype.itemsize
        return V

    def truncated(self, elem: _Element, row: int):
        return MeshFormatError(
            f"{self.path}: truncated PLY data: element '{elem.name}' row {row} of {elem.count} runs past the end of the file"
        )


class _Ascii:
    """Rows of an ascii body: positions are indices into the array of all numbers of the body."""

    def __init__(self, path, body: bytes):
        self.path, self.pos = path, 0
        if not body.strip():  # np.fromstring reads a blank string as [-1.]
            self.tokens = np.empty(0)
            return
        try:
            self.tokens = np.fromstring(body, sep=" ")
        except ValueError:
            for i, word in enumerate(body.split()):
                try:
                    float(word)
                except ValueError:
                    text = word[:40].decode("ascii", errors="replace")
                    raise MeshFormatError(f"{path}: ascii PLY data: '{text}' (number {i + 1}) is not a number") from None
            raise MeshFormatError(f"{path}: ascii PLY data cannot be parsed as numbers") from None

    def remaining(self) -> int:
        return len(self.tokens) - self.pos

    def min_row(self, elem: _Element) -> int:
        return len(elem.props)

    def layout(self, elem: _Element, row: int):
        """[(field name, first column, width)] and the row length in numbers, from the row's counts."""
        cols, p, tok = [], self.pos, self.tokens
        for k, prop in enumerate(elem.props):
            if prop.count_type is None:
                cols.append((f"s{k}", p - self.pos, None))
                p += 1
                continue
            if p >= len(tok):
                raise self.truncated(elem, row)
            c = tok[p]
            if not (np.isfinite(c) and c >= 0 and c == int(c)):
                raise MeshFormatError(
                    f"{self.path}: element '{elem.name}' row {row}: list '{prop.name}' length {c:g} "
                    "is not a non-negative integer"
                )
            c = int(c)
            cols.append((f"n{k}", p - self.pos, None))
            if c:
                cols.append((f"l{k}", p + 1 - self.pos, c))
            p += 1 + c
        if p > len(tok):
            raise self.truncated(elem, row)
        return cols, p - self.pos

    def scan(self, elem: _Element, row: int) -> dict:
        """Rows `row`.. of an element with one list property, whatever their list lengths."""
        L = _one_list(elem)
        prop = elem.props[L]
        a, b = L, len(elem.props) - L - 1
        tok, n, q, item = self.tokens, len(self.tokens), self.pos, self.tokens.item
        starts, counts = [], []
        for r in range(row, elem.count):
            at = q + a
            if at >= n:
                raise self.truncated(elem, r)
            c = item(at)
            if not (0 <= c < 2**53 and c == int(c)):
                raise MeshFormatError(
                    f"{self.path}: element '{elem.name}' row {r}: list '{prop.name}' length {c:g} "
                    "is not a non-negative integer"
                )
            starts.append(q)
            counts.append(int(c))
            q = at + 1 + int(c) + b
        if q > n:
            raise self.truncated(elem, elem.count - 1)
        starts, counts = np.array(starts, dtype=np.int64), np.array(counts, dtype=np.int64)
        out = {p.name: tok[starts + j] for j, p in enumerate(elem.props[:L])}
        out[prop.name] = _Ragged(counts, tok[np.repeat(starts + a + 1, counts) + _within(counts)])
        after = starts + a + 1 + counts
        out.update({p.name: tok[after + j] for j, p in enumerate(elem.props[L + 1 :])})
        self.pos = q
        return out

    def block(self, layout, k: int):
        cols, width = layout
        k = min(k, self.remaining() // width)
        rows = self.tokens[self.pos : self.pos + k * width].reshape(k, width)
        return {name: rows[:, c] if w is None else rows[:, c : c + w] for name, c, w in cols}

    def advance(self, layout, rows: int):
        self.pos += rows * layout[1]

    def truncated(self, elem: _Element, row: int):
        return MeshFormatError(
            f"{self.path}: truncated PLY data: element '{elem.name}' has fewer than the {elem.count} rows "
            f"its header declares (the data ends in row {row})"
        )


def _read_element(src, elem: _Element, keep: bool):
    """Read (keep=True) or skip one element. Returns {property name: [array per run]}, where a run is
    a stretch of rows with identical list lengths: scalars (rows,), lists (rows, length); when list
    lengths vary a lot, the last run holds all remaining rows, lists as _Ragged."""
    out = {p.name: [] for p in elem.props} if keep else None
    if not elem.props:  # rows without properties take no space
        return out
    row, want, runs = 0, elem.count, 0  # first try the whole element as one run
    scannable = _one_list(elem) is not None
    while row < elem.count:
        if scannable and runs >= 16 and row < 256 * runs:
            # list lengths change too often for runs to pay: find the rows one by one instead
            rest = src.scan(elem, row)
            if keep:
                for name, values in rest.items():
                    out[name].append(values)
            break
        runs += 1
        layout = src.layout(elem, row)
        block = src.block(layout, min(want, elem.count - row))
        n = len(next(iter(block.values())))
        if n == 0:
            raise src.truncated(elem, row)
        same = np.ones(n, dtype=bool)
        for k, prop in enumerate(elem.props):
            if prop.count_type is not None:
                same &= block[f"n{k}"] == block[f"n{k}"][0]
        n = int(np.argmin(same)) if not same.all() else n
        if keep:
            for k, prop in enumerate(elem.props):
                if prop.count_type is None:
                    out[prop.name].append(block[f"s{k}"][:n])
                elif f"l{k}" in block:
                    out[prop.name].append(block[f"l{k}"][:n])
                else:
                    out[prop.name].append(np.empty((n, 0)))
        src.advance(layout, n)
        row += n
        want = max(64, 2 * n)
    return out


def _indices(path, elem: _Element, name: str, runs):
    """Index runs as int64 arrays (rows, length), checking that they are integers."""
    out = []
    for r in runs:
        values = r.values if isinstance(r, _Ragged) else r
        if values.dtype.kind == "f" and values.size and not np.array_equal(values, np.round(values)):
            raise MeshFormatError(f"{path}: element '{elem.name}': list '{name}' holds non-integer vertex indices")
        # assigning into a fresh array is faster than astype on the unaligned fields of a record
        idx = np.empty(values.shape, dtype=np.int64)
        idx[...] = values
        out.append(_Ragged(r.counts, idx) if isinstance(r, _Ragged) else idx)
    return out


def read(path):
    with open(path, "rb") as f:
        data = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        # signalling-NaN bit patterns raise "invalid" in casts; validation reports such vertices
        with np.errstate(invalid="ignore", over="ignore"):
            return _read(path, data)
    finally:
        try:
            data.close()
        except BufferError:  # a traceback still holds a view; the map goes with it
            pass


def _read(path, data):
    encoding, elements, body = _header(path, data)
    order = _ENCODINGS[encoding]
    src = _Binary(path, data, body, order) if order else _Ascii(path, data[body:])

    unit = "bytes" if order else "numbers"
    need = 0
    for elem in elements:  # refuse impossible counts before allocating anything
        need += elem.count * src.min_row(elem)
        if need > src.remaining():
            raise MeshFormatError(
                f"{path}: truncated PLY data or corrupt header: element '{elem.name}' declares {elem.count} rows, "
                f"more than the file can hold ({src.remaining()} {unit} of data after the header)"
            )

    names = [e.name for e in elements]
    if "vertex" not in names:
        raise MeshFormatError(f"{path}: PLY file has no 'vertex' element")
    if "face" not in names and "tristrips" not in names:
        raise MeshFormatError(f"{path}: PLY file has neither a 'face' nor a 'tristrips' element")

    V, tris = None, []
    for elem in elements:
        props = {p.name: p for p in elem.props}
        if elem.name == "vertex" and V is None:
            missing = [a for a in "xyz" if a not in props or props[a].count_type is not None]
            if missing:
                raise MeshFormatError(f"{path}: element 'vertex' has no scalar property '{missing[0]}'")
            if order and all(p.count_type is None for p in elem.props):
                V = src.xyz(elem)
                continue
            cols = _read_element(src, elem, True)
            V = np.empty((elem.count, 3), dtype=np.float64)
            for j, a in enumerate("xyz"):
                V[:, j] = np.concatenate(cols[a]) if cols[a] else []
        elif elem.name == "face":
            lists = [n for n in _FACE_LISTS if n in props and props[n].count_type is not None]
            if not lists:
                raise MeshFormatError(f"{path}: element 'face' has no list property 'vertex_indices' or 'vertex_index'")
            prop = props[lists[0]]
            cols = _read_element(src, elem, True)
            for r in _indices(path, elem, prop.name, cols[prop.name]):
                tris.append(fan_triangulate(r.values, r.counts) if isinstance(r, _Ragged) else fan_triangulate(r.ravel(), np.full(len(r), r.shape[1])))
        elif elem.name == "tristrips":
            prop = props.get("vertex_indices")
            if prop is None or prop.count_type is None:
                raise MeshFormatError(f"{path}: element 'tristrips' has no list property 'vertex_indices'")
            cols = _read_element(src, elem, True)
            runs = _indices(path, elem, prop.name, cols[prop.name])
            # rows are separate strips: end each with a restart
            flat = [
                np.insert(r.values, np.cumsum(r.counts), -1) if isinstance(r, _Ragged)
                else np.hstack([r, np.full((len(r), 1), -1, dtype=np.int64)]).ravel()
                for r in runs
            ]
            tris.append(strip_triangles(np.concatenate(flat) if flat else np.empty(0, np.int64)))
        else:
            _read_element(src, elem, False)
    if len(tris) == 1:
        return V, tris[0]
    return V, np.concatenate(tris) if tris else np.empty((0, 3), dtype=np.int64)


def write(f, V, F, normals=None):
    """Write V (n, 3) and F (m, 3) as binary little-endian PLY with double coordinates. With corner
    normals (m, 3, 3), each vertex carries nx ny nz: a vertex is split into one copy per distinct
    normal around it (multimorph.mesh.normals.split_vertices) and unused vertices are dropped, so
    the file then holds more vertices than V, coincident ones at creases."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F)
    props = "property double x\nproperty double y\nproperty double z\n"
    if normals is not None:
        V, F, N, _ = split_vertices(V, F, normals)
        V = np.hstack([V, N])  # rows x y z nx ny nz
        props += "property double nx\nproperty double ny\nproperty double nz\n"
    if len(V) > np.iinfo(np.int32).max:
        raise MeshFormatError(f"mesh: {len(V)} vertices do not fit the 32-bit indices of a PLY file")
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by multimorph\n"
        f"element vertex {len(V)}\n{props}"
        f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    faces = np.empty(len(F), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    faces["n"] = 3
    faces["v"] = F
    f.write(header.encode("ascii"))
    f.write(np.ascontiguousarray(V, dtype="<f8").tobytes())
    f.write(faces.tobytes())
