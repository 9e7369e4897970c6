"""STL, binary and ASCII.

STL stores every triangle with its own three corner positions; the reader welds corners with
exactly the same position into one vertex, numbered in the order of first appearance. A file is
binary when its size is exactly 84 + 50 * (the triangle count in bytes 80-84), whatever its first
bytes say: many binary writers start the 80-byte header with "solid". The writer writes binary
STL (float32 positions, unit face normals), so positions round-trip only to float32 precision.
"""

from __future__ import annotations

import re

import numpy as np

from ...errors import MeshFormatError
from ..measure import cross
from .obj import counts_per_line, parse_floats, strip_bom, token_starts

EXTENSIONS = (".stl",)

_RECORD = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attr", "<u2")])
_HEADER = b"binary STL written by multimorph".ljust(80)
_HASH_MULT = (0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9)
_VERTEX = re.compile(rb"(?<![^\s])vertex[ \t]+([^\n]*)")


def read(path):
    """Read an STL file. Returns V (n, 3) float64 (welded corners) and F (m, 3) int64."""
    with open(path, "rb") as f:
        data = f.read()
    if len(data) >= 84:
        n = int.from_bytes(data[80:84], "little")
        if len(data) == 84 + 50 * n:
            return _read_binary(path, data, n)
    text = strip_bom(data)
    if _looks_ascii(text):
        return _read_ascii(path, text)
    if len(data) < 84:
        raise MeshFormatError(
            f"{path}: too short for a binary STL ({len(data)} bytes, the header alone is 84) and not ASCII STL"
        )
    n = int.from_bytes(data[80:84], "little")
    raise MeshFormatError(
        f"{path}: binary STL header declares {n} triangles ({84 + 50 * n} bytes) but the file has "
        f"{len(data)} bytes; the file is truncated or corrupt"
    )


def _looks_ascii(data: bytes) -> bool:
    start = data[:1024].lstrip()
    if start[:5].lower() != b"solid":
        return False
    # A binary header may also start with "solid", but binary data soon has control bytes (the
    # triangle count and the attribute words hold zero bytes); text has none.
    return not re.search(rb"[\x00-\x08\x0e-\x1f]", data[:1024])


def _read_binary(path, data: bytes, n: int):
    if n == 0:
        raise MeshFormatError(f"{path}: the binary STL contains no triangles")
    records = np.frombuffer(data, dtype=_RECORD, count=n, offset=84)
    return weld(records["corners"].reshape(-1, 3))


def _read_ascii(path, data: bytes):
    if b"VERTEX" in data or b"FACET" in data or b"ENDSOLID" in data:
        data = data.lower()  # some CAD exporters shout
    lines = data.rstrip().rsplit(b"\n", 1)
    if not lines[-1].strip().startswith(b"endsolid"):
        raise MeshFormatError(f"{path}: the ASCII STL ends without 'endsolid'; the file is truncated")
    parts = _VERTEX.findall(data)
    if not parts:
        raise MeshFormatError(f"{path}: the ASCII STL contains no triangles")
    text = b"\n".join(parts) + b"\n"
    buf = np.frombuffer(text, dtype=np.uint8)
    lengths = np.fromiter(map(len, parts), dtype=np.int64, count=len(parts)) + 1
    offsets = np.cumsum(lengths) - lengths
    tok = token_starts(buf)
    per = counts_per_line(tok, offsets)
    bad = np.flatnonzero(per != 3)
    if bad.size:
        k = int(bad[0])
        match = next(m for i, m in enumerate(_VERTEX.finditer(data)) if i == k)
        line = data.count(b"\n", 0, match.start()) + 1
        raise MeshFormatError(f"{path}: line {line}: a 'vertex' line needs exactly three numbers")
    loops = data.count(b"endloop")
    if len(parts) != 3 * loops:
        raise MeshFormatError(
            f"{path}: {len(parts)} vertices in {loops} facets; every STL facet must have exactly 3 vertices"
        )
    try:
        P = parse_floats(text, 3 * len(parts)).reshape(-1, 3)
    except ValueError:
        raise MeshFormatError(f"{path}: malformed number in a 'vertex' line") from None
    return weld(P)


def weld(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge corners P (3m, 3) with bit-identical positions (0.0 and -0.0 count as equal).

    Returns V (n, 3) float64 in order of first appearance and F (m, 3) int64."""
    P = np.ascontiguousarray(P) + P.dtype.type(0)  # -0.0 + 0.0 is +0.0
    if P.dtype == np.float32:
        b = P.view(np.uint32).reshape(-1, 3).astype(np.uint64)
        keys = [(b[:, 0] << np.uint64(32)) | b[:, 1], b[:, 2]]
    else:
        b = P.astype(np.float64).view(np.uint64).reshape(-1, 3)
        keys = [b[:, 0].copy(), b[:, 1].copy(), b[:, 2].copy()]
    # Sorting one 64-bit hash is much faster than a lexsort of the keys; equal hashes of
    # different positions are detected below, and then the exact lexsort decides.
    h = np.zeros(len(P), dtype=np.uint64)
    for key, mult in zip(keys, _HASH_MULT):
        h ^= key * np.uint64(mult)
        h ^= h >> np.uint64(29)
    order = np.argsort(h)
    new = np.ones(len(order), dtype=bool)
    sorted_h = h[order]
    new[1:] = sorted_h[1:] != sorted_h[:-1]
    differ = np.zeros(len(order) - 1, dtype=bool)
    for key in keys:
        k = key[order]
        differ |= k[1:] != k[:-1]
    if (differ & ~new[1:]).any():
        order = np.lexsort(keys[::-1])
        differ[:] = False
        for key in keys:
            k = key[order]
            differ |= k[1:] != k[:-1]
        new[1:] = differ
    starts = np.flatnonzero(new)
    first = np.minimum.reduceat(order, starts)  # first appearance of each distinct position
    group = np.cumsum(new) - 1
    rank = np.empty(first.size, dtype=np.int64)
    rank[np.argsort(first)] = np.arange(first.size)
    inverse = np.empty(len(P), dtype=np.int64)
    inverse[order] = rank[group]
    return P[np.sort(first)].astype(np.float64), inverse.reshape(-1, 3)


def write(f, V, F):
    """Write V (n, 3) and F (m, 3) as binary STL with unit face normals (zero for degenerate faces)."""
    T = V[F]
    normal = cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)
    records = np.zeros(len(F), dtype=_RECORD)
    records["normal"] = normal
    records["corners"] = T
    f.write(_HEADER)
    f.write(len(F).to_bytes(4, "little"))
    f.write(records.tobytes())
