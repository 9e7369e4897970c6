"""Wavefront OBJ: geometry from `v` and `f` lines only.

Vertices keep the file's order and are never split at texture or normal seams (an `f 1/5/2` corner
is vertex 1, whatever its texture index). Polygons are fan-triangulated; negative (relative)
indices are resolved against the vertices read so far. Extra `v` components (w, or r g b colours)
are ignored, as are all other statements (vt, vn, g, o, s, usemtl, ...).

The writer writes `v` and `f` lines, and given corner normals also `vn` lines with `f v//vn` corners.

Reading is vectorized over the whole file: lines are located with numpy, the `v` lines are parsed
by one `np.fromstring` call and the face corners by a vectorized digit parser. Anything the fast
path does not expect (a malformed line, indented statements, line continuations) sends the file
through a plain line-by-line reader, which is also what names the offending line in errors.

This module also holds the small byte-level helpers shared by the other text formats (OFF, TRI).
"""

from __future__ import annotations

import re
import warnings

import numpy as np

from ...errors import MeshFormatError
from ..normals import indexed_normals
from .polygons import fan_triangulate

EXTENSIONS = (".obj",)
NORMALS = "indexed"  # see formats/__init__.py

# Whitespace as C's isspace() sees it, which is also what np.fromstring(sep=" ") skips.
WS = np.zeros(256, dtype=bool)
WS[[9, 10, 11, 12, 13, 32]] = True
_DIGITS = 19  # an int64 has at most 19 decimal digits


def strip_bom(data: bytes) -> bytes:
    """Drop a UTF-8 byte order mark, which would otherwise hide the first line's keyword."""
    return data[3:] if data.startswith(b"\xef\xbb\xbf") else data


class _Unusual(Exception):
    """The fast path cannot decide; the careful line-by-line reader takes over."""


def parse_floats(text: bytes, count: int) -> np.ndarray:
    """Exactly `count` whitespace-separated floats from `text` (bytes), else ValueError."""
    with warnings.catch_warnings():
        # numpy < 2.3 only warns (and truncates) on unparsable text; make it an error everywhere.
        warnings.simplefilter("error", DeprecationWarning)
        try:
            out = np.fromstring(text, dtype=np.float64, sep=" ")
        except DeprecationWarning as exc:
            raise ValueError(str(exc)) from None
    if out.size != count:
        raise ValueError(f"expected {count} numbers, found {out.size}")
    return out


def token_starts(buf: np.ndarray) -> np.ndarray:
    """Positions (k,) of the first byte of every token of buf (uint8, (b,)).

    Any byte <= 32 separates tokens: a plain comparison is several times faster than a lookup
    table. Control bytes that are not whitespace still fail the number parsing that follows."""
    word = buf > 32
    starts = np.flatnonzero(word[1:] > word[:-1]) + 1
    if buf.size and word[0]:
        starts = np.concatenate(([0], starts))
    return starts


def parse_ints_at(buf: np.ndarray, pos: np.ndarray, stop=b"") -> tuple[np.ndarray, np.ndarray]:
    """Parse the optionally signed decimal integer starting at each position `pos` (k,) of buf.

    An integer must have at least one digit and end at whitespace or at one of the bytes in `stop`.
    Returns values (k,) int64 and ok (k,) bool. buf (uint8) must end in whitespace.
    """
    # padding lets every position look _DIGITS + 1 bytes ahead without bounds checks
    buf = np.concatenate((buf, np.full(_DIGITS + 2, 32, dtype=np.uint8)))
    first = buf[pos]
    negative = first == 45
    p = pos + (negative | (first == 43))
    value = np.zeros(pos.size, dtype=np.int64)
    active = np.ones(pos.size, dtype=bool)
    ndigits = np.zeros(pos.size, dtype=np.int64)
    for k in range(_DIGITS):
        d = buf[p + k] - np.uint8(48)  # non-digits wrap around to >= 10
        active &= d < 10
        if not active.any():
            break
        value = np.where(active, value * 10 + d, value)
        ndigits += active
    term = buf[p + ndigits]
    ok_end = WS[term]
    for s in stop:
        ok_end |= term == s
    ok = (ndigits > 0) & ok_end
    value[negative] *= -1
    return value, ok


def parse_ints(text: bytes, count: int) -> np.ndarray:
    """Exactly `count` whitespace-separated integers from `text` (bytes), else ValueError."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        try:
            out = np.fromstring(text, dtype=np.int64, sep=" ")
        except DeprecationWarning as exc:
            raise ValueError(str(exc)) from None
    if out.size != count:
        raise ValueError(f"expected {count} integers, found {out.size}")
    return out


def counts_per_line(tok: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Number of tokens (sorted positions tok (k,)) on each line starting at offsets (l,)."""
    first = np.searchsorted(tok, offsets)
    return np.diff(first, append=tok.size)


def line_table(buf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start (l,) and end (l,) offsets of every line of buf (uint8, must end in b"\\n"); end is the
    offset of the line's newline."""
    ends = np.flatnonzero(buf == 10)
    starts = np.empty_like(ends)
    starts[:1] = 0
    starts[1:] = ends[:-1] + 1
    return starts, ends


def gather_lines(data: bytes, starts: np.ndarray, ends: np.ndarray, rows: np.ndarray):
    """Concatenate the chosen lines `rows` (r,) of data, newline included.

    Returns the bytes as a writable uint8 array (b,) and the offset (r,) of each line in it."""
    if rows.size == 0:
        return np.zeros(1, dtype=np.uint8) + 10, np.zeros(0, dtype=np.int64)
    lengths = ends[rows] + 1 - starts[rows]
    offsets = np.cumsum(lengths) - lengths
    # consecutive rows are copied as one slice, so a file of few blocks is a few copies
    breaks = np.flatnonzero(np.diff(rows) != 1) + 1
    first = rows[np.concatenate(([0], breaks))]
    last = rows[np.concatenate((breaks - 1, [rows.size - 1]))]
    view = memoryview(data)
    joined = bytearray().join(view[s:e] for s, e in zip(starts[first].tolist(), (ends[last] + 1).tolist()))
    return np.frombuffer(joined, dtype=np.uint8), offsets


def text_lines(data: bytes):
    """Tokenize a whole text file for the line-structured formats (OFF, TRI).

    Returns buf (b,) uint8 ending in a newline, the start (l,) and end (l,) offsets of every line,
    the start offset (k,) of every token and the number of tokens (l,) on every line."""
    if not data.endswith(b"\n"):
        data += b"\n"
    buf = np.frombuffer(data, dtype=np.uint8)
    starts, ends = line_table(buf)
    tok = token_starts(buf)
    return buf, starts, ends, tok, counts_per_line(tok, starts)


def _read_fast(data: bytes):
    if not data.endswith(b"\n"):
        data += b"\n"
    if b"\\\n" in data or b"\\\r\n" in data:
        raise _Unusual("line continuation")
    if b"#" in data:
        # Comments run to the end of the line; dropping them keeps line numbers.
        data = re.sub(rb"#[^\n]*", b"", data)
    buf = np.frombuffer(data, dtype=np.uint8)
    starts, ends = line_table(buf)
    c0 = buf[starts]
    c1 = buf[np.minimum(starts + 1, buf.size - 1)]
    statement = WS[c1] & (c0 != 10)
    is_v = statement & (c0 == ord("v"))
    is_f = statement & (c0 == ord("f"))

    indented = np.flatnonzero((c0 == 32) | (c0 == 9))
    for i in indented.tolist():
        s = data[starts[i] : ends[i]].lstrip()
        if s[:1] in (b"v", b"f") and (len(s) == 1 or s[1:2].isspace()):
            raise _Unusual("indented statement")

    # vertices
    vrows = np.flatnonzero(is_v)
    vbuf, voff = gather_lines(data, starts, ends, vrows)
    vbuf[voff] = 32  # blank the 'v' keyword
    nv = vrows.size
    if nv:
        tok = token_starts(vbuf)
        per_line = counts_per_line(tok, voff)
        if per_line.min() < 3:
            raise _Unusual("short v line")
        try:
            nums = parse_floats(vbuf.tobytes(), int(tok.size))
        except ValueError:
            raise _Unusual("bad number") from None
        if (per_line == 3).all():
            V = nums.reshape(-1, 3)
        else:
            first = np.cumsum(per_line) - per_line
            V = nums[first[:, None] + np.arange(3)]
    else:
        V = np.zeros((0, 3))

    # faces
    frows = np.flatnonzero(is_f)
    if frows.size == 0:
        return V, np.zeros((0, 3), dtype=np.int64)
    fbuf, foff = gather_lines(data, starts, ends, frows)
    fbuf[foff] = 32  # blank the 'f' keyword
    tok = token_starts(fbuf)
    counts = counts_per_line(tok, foff)
    if counts.min() < 3:
        raise _Unusual("short f line")
    if b"/" in data:
        raw, ok = parse_ints_at(fbuf, tok, stop=b"/")
        if not ok.all():
            raise _Unusual("bad index")
    else:
        try:
            raw = parse_ints(fbuf.tobytes(), int(tok.size))
        except ValueError:
            raise _Unusual("bad index") from None
    if (raw > 0).all():
        idx = raw - 1
    else:
        # vertices defined before each face line, for relative (negative) indices
        before = np.repeat(np.cumsum(is_v)[frows], counts)
        idx = np.where(raw > 0, raw - 1, before + raw)
    if (raw == 0).any() or (idx < 0).any() or (idx >= nv).any():
        raise _Unusual("index out of range")
    return V, fan_triangulate(idx, counts)


def _snippet(line: bytes) -> str:
    text = line.strip().decode("utf-8", errors="replace")
    return text if len(text) <= 60 else text[:57] + "..."


def _read_careful(data: bytes, path):
    """Line-by-line reader: the reference behaviour, and the one that names the bad line."""
    V_rows = []
    polys = []  # (line number, [0-based indices])
    lines = data.replace(b"\r\n", b"\n").split(b"\n")
    lineno = 0
    pending = b""
    pending_no = 0
    for lineno, raw in enumerate(lines, 1):
        line = pending + raw
        if not pending:
            pending_no = lineno
        if line.endswith(b"\\"):
            pending = line[:-1] + b" "
            continue
        pending = b""
        body = line.split(b"#", 1)[0]
        parts = body.split()
        if not parts or parts[0] not in (b"v", b"f"):
            continue
        where = f"{path}: line {pending_no}"
        if parts[0] == b"v":
            if len(parts) < 4:
                raise MeshFormatError(f"{where}: a 'v' line needs three numbers, got '{_snippet(line)}'")
            try:
                V_rows.append([float(x) for x in parts[1:4]])
                [float(x) for x in parts[4:]]
            except ValueError:
                raise MeshFormatError(f"{where}: malformed vertex '{_snippet(line)}'") from None
        else:
            corners = parts[1:]
            if len(corners) < 3:
                raise MeshFormatError(f"{where}: a face needs at least 3 corners, got '{_snippet(line)}'")
            try:
                idx = [int(c.split(b"/", 1)[0]) for c in corners]
            except ValueError:
                raise MeshFormatError(f"{where}: malformed face '{_snippet(line)}'") from None
            out = []
            for i in idx:
                if i == 0:
                    raise MeshFormatError(f"{where}: face index 0 is invalid (OBJ indices start at 1)")
                j = i - 1 if i > 0 else len(V_rows) + i
                if j < 0:
                    raise MeshFormatError(
                        f"{where}: relative face index {i} reaches before the first vertex "
                        f"(only {len(V_rows)} vertices so far)"
                    )
                out.append(j)
            polys.append((pending_no, out))
    nv = len(V_rows)
    tris = []
    for no, idx in polys:
        if max(idx) >= nv:
            raise MeshFormatError(
                f"{path}: line {no}: face index {max(idx) + 1} is beyond the {nv} vertices of the file"
            )
        tris.extend((idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1))
    V = np.array(V_rows, dtype=np.float64).reshape(-1, 3)
    return V, np.array(tris, dtype=np.int64).reshape(-1, 3)


def read(path):
    """Read an OBJ file. Returns V (n, 3) float64 in file order and F (m, 3) int64 (0-based)."""
    with open(path, "rb") as f:
        data = strip_bom(f.read())
    if b"\n" not in data and b"\r" in data:
        data = data.replace(b"\r", b"\n")  # classic Mac line ends
    try:
        return _read_fast(data)
    except _Unusual:
        return _read_careful(data, path)


def write(f, V, F, normals=None):
    """Write V (n, 3) and F (m, 3) as OBJ; %.17g keeps every float64 exactly. With corner normals
    (m, 3, 3), their distinct values are `vn` lines and each corner is `v//vn`: the vertices are
    written as they are, so the file reads back with the same V and F."""
    f.write((("v %.17g %.17g %.17g\n" * len(V)) % tuple(V.ravel().tolist())).encode())
    if normals is None:
        f.write((("f %d %d %d\n" * len(F)) % tuple((F + 1).ravel().tolist())).encode())
        return
    U, FN = indexed_normals(normals)
    f.write((("vn %.17g %.17g %.17g\n" * len(U)) % tuple(U.ravel().tolist())).encode())
    corners = np.stack([F + 1, FN + 1], axis=2)  # (m, 3, 2): vertex and normal of each corner
    f.write((("f %d//%d %d//%d %d//%d\n" * len(F)) % tuple(corners.ravel().tolist())).encode())
