"""Keyframe files: XML (`.xml`) and JSON (`.json`), the same content in both.

XML, version 1::

    <?xml version="1.0" encoding="UTF-8"?>
    <multimorph-animation version="1" objects="3" interpolation="linear">
      <object name="lion-01"/>            <!-- optional: none, or exactly `objects` of them -->
      <object name="lion-02"/>
      <object name="lion-03"/>
      <key time="0.0"><w>1</w><w>0</w><w>0</w></key>
      <key time="1.5" weights="0 1 0"/>   <!-- or the weights as one attribute -->
    </multimorph-animation>

- root `multimorph-animation`: `version` (required, "1"), `objects` (required, the number of
  shapes N), `interpolation` (optional: linear (default), step or smooth);
- `object` elements (optional, before the keys): one `name` each, in shape order;
- `key` elements: `time` in seconds (required, unique), and N weights, either as N `<w>` child
  elements or as a `weights` attribute of N numbers separated by spaces or commas, not both.

No other elements or attributes are allowed. Files with a DTD, entity declarations or references
to external resources are refused, as are files over MAX_BYTES and nesting deeper than the schema.

JSON::

    {"objects": 3, "names": ["a", "b", "c"], "interpolation": "linear",
     "keys": [{"time": 0.0, "weights": [1, 0, 0]}, {"time": 1.5, "weights": [0, 1, 0]}]}

with `names` and `interpolation` optional. The names are informational: an animation is for any
N shapes, as in the original; `load_keyframes(path, objects=n)` checks the count.
"""

from __future__ import annotations

import io
import json
import math
import re
from pathlib import Path
from xml.etree.ElementTree import ParseError

from ..errors import MultimorphError
from ..mesh.io import read_limited
from .keyframes import INTERPOLATIONS, Keyframes

ROOT = "multimorph-animation"
VERSION = "1"
MAX_BYTES = 16 * 1024 * 1024  # 16 MiB: about half a million keys of 8 weights, far above real use
_MAX_DEPTH = 3  # root > key > w
_SPLIT = re.compile(r"[\s,]+")


def _fail(path, message):
    raise MultimorphError(f"{path}: {message}")


def _read_bytes(path: Path) -> bytes:
    data = read_limited(path, MAX_BYTES, "keyframe file")
    if not data.strip():
        _fail(path, "the file is empty")
    return data


def _number(path, text, what) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        _fail(path, f"{what} is '{str(text)[:40]}', not a number")
    if not math.isfinite(value):
        _fail(path, f"{what} is '{str(text)[:40]}', not a finite number")
    return value


def _count(path, text, what) -> int:
    if not isinstance(text, str) or not re.fullmatch(r"\s*\+?[0-9]{1,9}\s*", text) or int(text) < 1:
        _fail(path, f"{what} is '{str(text)[:40]}', not a positive whole number")
    return int(text)


def _interpolation(path, value) -> str:
    if value is None:
        return "linear"
    if value not in INTERPOLATIONS:
        _fail(path, f"unknown interpolation '{str(value)[:40]}'; use one of {', '.join(INTERPOLATIONS)}")
    return value


def _build(path, objects, names, interpolation, times, weights, fmt) -> Keyframes:
    if not times:
        _fail(path, "the animation has no keys")
    for i, w in enumerate(weights):
        if len(w) != objects:
            _fail(path, f"key {i + 1} (time {times[i]:g} s) has {len(w)} weights, but the {fmt} says objects={objects}")
    if names is not None and len(names) != objects:
        _fail(path, f"{len(names)} object names, but the {fmt} says objects={objects}")
    try:
        return Keyframes(times, weights, interpolation, names)
    except MultimorphError as exc:  # duplicate times and the like, said about this file
        message = str(exc).removeprefix("keyframes: ")
        raise MultimorphError(f"{path}: {message}") from None


# --- XML -------------------------------------------------------------------------------------


def _parse_xml(path: Path, data: bytes):
    """The root element, parsed with defusedxml (no DTD, no entities, no external references)."""
    from defusedxml import DefusedXmlException
    from defusedxml.ElementTree import iterparse

    depth, root = 0, None
    try:
        for event, element in iterparse(
            io.BytesIO(data), events=("start", "end"), forbid_dtd=True, forbid_entities=True, forbid_external=True
        ):
            if event == "start":
                depth += 1
                if root is None:
                    root = element
                if depth > _MAX_DEPTH:
                    _fail(path, f"elements nested {depth} deep; a keyframe file nests at most {_MAX_DEPTH} deep")
            else:
                depth -= 1
    except DefusedXmlException as exc:
        kind = type(exc).__name__
        what = {
            "DTDForbidden": "the file has a DTD (<!DOCTYPE ...>)",
            "EntitiesForbidden": "the file declares entities",
            "ExternalReferenceForbidden": "the file refers to an external resource",
        }.get(kind, f"the file uses a forbidden XML feature ({kind})")
        _fail(path, f"{what}, which keyframe files must not have; remove it")
    except ParseError as exc:
        _fail(path, f"not well-formed XML ({exc})")
    except (ValueError, RecursionError, MemoryError) as exc:
        _fail(path, f"not a keyframe file ({type(exc).__name__})")
    return root


def _attributes(path, element, allowed, where):
    extra = sorted(set(element.attrib) - set(allowed))
    if extra:
        _fail(path, f"{where} has an unknown attribute '{extra[0]}' (allowed: {', '.join(allowed) or 'none'})")


def _read_xml(path: Path, data: bytes) -> Keyframes:
    root = _parse_xml(path, data)
    if root.tag != ROOT:
        _fail(path, f"the root element is <{str(root.tag)[:40]}>, not <{ROOT}>; not a multimorph keyframe file")
    _attributes(path, root, ("version", "objects", "interpolation"), f"<{ROOT}>")
    if "version" not in root.attrib:
        _fail(path, f"<{ROOT}> has no version attribute")
    version = root.get("version").strip()
    if version != VERSION:
        _fail(path, f"keyframe file version {version[:20]} is not supported (this multimorph reads version {VERSION})")
    if "objects" not in root.attrib:
        _fail(path, f"<{ROOT}> has no objects attribute (the number of shapes)")
    objects = _count(path, root.get("objects"), "objects")
    interpolation = _interpolation(path, root.get("interpolation"))
    if (root.text or "").strip():
        _fail(path, f"<{ROOT}> holds text '{root.text.strip()[:40]}'; it holds only <object> and <key> elements")
    names, times, weights = [], [], []
    for child in root:
        tail = (child.tail or "").strip()
        if tail:
            _fail(path, f"text '{tail[:40]}' between elements; only <object> and <key> elements are allowed")
        if child.tag == "object":
            if times:
                _fail(path, "an <object> after a <key>; list the objects before the keys")
            _attributes(path, child, ("name",), "<object>")
            if "name" not in child.attrib or len(child):
                _fail(path, f"<object> {len(names) + 1} must be an empty element with a name attribute")
            names.append(child.get("name"))
        elif child.tag == "key":
            where = f"key {len(times) + 1}"
            _attributes(path, child, ("time", "weights"), f"<key> {len(times) + 1}")
            if "time" not in child.attrib:
                _fail(path, f"{where} has no time attribute")
            time = _number(path, child.get("time"), f"the time of {where}")
            where = f"key {len(times) + 1} (time {time:g} s)"
            if "weights" in child.attrib:
                if len(child) or (child.text or "").strip():
                    _fail(path, f"{where} has both a weights attribute and <w> elements; give one of them")
                items = [x for x in _SPLIT.split(child.get("weights").strip()) if x]
            else:
                if (child.text or "").strip():
                    _fail(path, f"{where} holds text '{child.text.strip()[:40]}'; put each weight in a <w> element")
                items = []
                for w in child:
                    if w.tag != "w" or w.attrib or len(w) or (w.tail or "").strip():
                        _fail(path, f"{where} holds <{str(w.tag)[:40]}>; a key holds only <w>number</w> elements")
                    items.append((w.text or "").strip())
            weights.append([_number(path, x, f"weight {i + 1} of {where}") for i, x in enumerate(items)])
            times.append(time)
        else:
            _fail(path, f"unknown element <{str(child.tag)[:40]}>; <{ROOT}> holds only <object> and <key> elements")
    return _build(path, objects, names or None, interpolation, times, weights, "file")


def _xml_text(keys: Keyframes) -> str:
    from xml.sax.saxutils import quoteattr

    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<{ROOT} version="{VERSION}" objects="{keys.objects}" interpolation="{keys.interpolation}">',
    ]
    for name in keys.names or ():
        lines.append(f"  <object name={quoteattr(name)}/>")
    for t, w in zip(keys.times, keys.weights):
        # repr gives the shortest text that reads back as the same float
        lines.append(f'  <key time="{float(t)!r}">' + "".join(f"<w>{float(x)!r}</w>" for x in w) + "</key>")
    lines.append(f"</{ROOT}>")
    return "\n".join(lines) + "\n"


# --- JSON ------------------------------------------------------------------------------------


def _read_json(path: Path, data: bytes) -> Keyframes:
    def refuse_constant(name):
        _fail(path, f"'{name}' is not a finite number")

    try:
        doc = json.loads(data.decode("utf-8"), parse_constant=refuse_constant)
    except UnicodeDecodeError:
        _fail(path, "not UTF-8 text")
    except ValueError as exc:
        _fail(path, f"not valid JSON ({exc})")
    except RecursionError:
        _fail(path, "JSON nested too deeply")
    if not isinstance(doc, dict):
        _fail(path, "the JSON document is not an object with 'objects' and 'keys'")
    extra = sorted(set(doc) - {"objects", "names", "interpolation", "keys"})
    if extra:
        _fail(path, f"unknown field '{extra[0][:40]}' (allowed: objects, names, interpolation, keys)")
    objects = doc.get("objects")
    if isinstance(objects, bool) or not isinstance(objects, int) or objects < 1:
        _fail(path, f"'objects' is {json.dumps(objects)[:40]}, not a positive whole number (the number of shapes)")
    names = doc.get("names")
    if names is not None and (not isinstance(names, list) or not all(isinstance(x, str) for x in names)):
        _fail(path, "'names' must be a list of strings")
    interpolation = doc.get("interpolation")
    if interpolation is not None and not isinstance(interpolation, str):
        _fail(path, "'interpolation' must be a string")
    interpolation = _interpolation(path, interpolation)
    keys = doc.get("keys")
    if not isinstance(keys, list):
        _fail(path, "'keys' must be a list of {\"time\": seconds, \"weights\": [...]} objects")
    times, weights = [], []
    for i, key in enumerate(keys):
        where = f"key {i + 1}"
        if not isinstance(key, dict) or set(key) != {"time", "weights"}:
            _fail(path, f"{where} must be an object with exactly 'time' and 'weights'")
        t, w = key["time"], key["weights"]
        if isinstance(t, bool) or not isinstance(t, (int, float)):
            _fail(path, f"the time of {where} is {json.dumps(t)[:40]}, not a number")
        where = f"key {i + 1} (time {t:g} s)"
        if not isinstance(w, list) or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in w):
            _fail(path, f"the weights of {where} must be a list of numbers")
        times.append(float(t))
        weights.append([float(x) for x in w])
    return _build(path, objects, names, interpolation, times, weights, "file")


def _json_text(keys: Keyframes) -> str:
    doc = {"objects": keys.objects}
    if keys.names is not None:
        doc["names"] = list(keys.names)
    doc["interpolation"] = keys.interpolation
    key_lines = [
        json.dumps({"time": float(t), "weights": [float(x) for x in w]}) for t, w in zip(keys.times, keys.weights)
    ]
    head = json.dumps(doc)[:-1]
    return head + ', "keys": [\n  ' + ",\n  ".join(key_lines) + "\n]}\n"


# --- entry points ----------------------------------------------------------------------------

_FORMATS = {".xml": (_read_xml, _xml_text), ".json": (_read_json, _json_text)}


def _format(path: Path):
    fmt = _FORMATS.get(path.suffix.lower())
    if fmt is None:
        _fail(path, "unknown keyframe file type; use .xml or .json")
    return fmt


def load_keyframes(path, objects: int | None = None) -> Keyframes:
    """Read a keyframe file (.xml or .json, see the module docstring). With `objects`, check that
    the animation has one weight per shape of that many shapes in use."""
    path = Path(path)
    reader, _ = _format(path)
    keys = reader(path, _read_bytes(path))
    if objects is not None and keys.objects != objects:
        _fail(
            path,
            f"the animation is for {keys.objects} objects but {objects} shapes are in use; "
            f"give {keys.objects} shapes, or make an animation with {objects} weights per key",
        )
    return keys


def save_keyframes(path, keys: Keyframes) -> None:
    """Write keys to path (.xml or .json by the extension), atomically; floats round-trip exactly."""
    from ..mesh.io import atomic_open

    path = Path(path)
    _, writer = _format(path)
    try:
        with atomic_open(path) as f:
            f.write(writer(keys).encode("utf-8"))
    except OSError as exc:
        _fail(path, f"cannot be written ({exc.strerror or exc})")
