"""Frames to video, and a whole animation rendered frame by frame.

Outputs, by the path: `.mp4` (H.264, yuv420p, so every player opens it), `.webm` (VP9, yuv420p),
`.gif` (one palette made for the whole clip), or a folder of PNG frames `frame_00000.png`, ...
(a path without a suffix, or an existing folder). Video goes through the ffmpeg binary that ships
with the imageio-ffmpeg package; yuv420p needs an even width and height.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from ..errors import MultimorphError
from .raster import (
    DEFAULT_BACKGROUND, DEFAULT_COLOR, DEFAULT_VIEW, WIRE_COLOR, parse_color, parse_size, parse_view, shared_renderer,
    write_png,
)

VIDEO_SUFFIXES = (".mp4", ".webm", ".gif")
_CODECS = {
    ".mp4": ("libx264", ["-crf", "18", "-preset", "medium", "-movflags", "+faststart"]),
    ".webm": ("libvpx-vp9", ["-crf", "32", "-b:v", "0", "-row-mt", "1", "-deadline", "good", "-cpu-used", "4"]),
    # one palette for the whole clip (ffmpeg reads every frame first); no dithering: colours in the
    # palette stay exact and nothing crawls from frame to frame
    ".gif": ("gif", ["-vf", "split[a][b];[a]palettegen=stats_mode=full:reserve_transparent=0[p];[b][p]paletteuse=dither=none", "-loop", "0"]),
}


def output_kind(path) -> str:
    """'.mp4', '.webm', '.gif', or 'frames' (a folder of PNGs) for an output path."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        return suffix
    if path.is_dir() or suffix == "" or str(path).endswith(os.sep):
        return "frames"
    raise MultimorphError(f"{path}: unknown video type '{suffix}'; use .mp4, .webm, .gif, or a folder for PNG frames")


class _Progress:
    """progress: None (silent), True (a tqdm bar on stderr), or a callable(done, total)."""

    def __init__(self, progress, total, what):
        self.bar, self.call = None, None
        if progress is True:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="frame", desc=what, leave=False, disable=None)  # hidden when not a terminal
        elif callable(progress):
            self.call = progress
        self.done, self.total = 0, total

    def step(self):
        self.done += 1
        if self.bar is not None:
            self.bar.update(1)
        if self.call is not None:
            self.call(self.done, self.total)

    def close(self):
        if self.bar is not None:
            self.bar.close()


class VideoWriter:
    """Write (H, W, 3) uint8 frames to path (see the module docstring) at fps frames per second:
    `with VideoWriter(path, (W, H), fps) as out: out.write(image)`. The file appears only when the
    writer closes without an error (written under a temporary name, then renamed)."""

    def __init__(self, path, size, fps: float = 30.0):
        from ..animate.keyframes import check_frame_rate

        self.path = Path(path)
        self.kind = output_kind(self.path)
        self.size = parse_size(size)
        self.fps = check_frame_rate(fps, self.path)
        self.count = 0
        self._gen = None
        self._tmp = None
        w, h = self.size
        if self.kind == "frames":
            try:
                self.path.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise MultimorphError(f"{self.path}: the folder cannot be created ({exc.strerror or exc})") from None
            return
        if self.kind in (".mp4", ".webm") and (w % 2 or h % 2):
            raise MultimorphError(
                f"{self.path}: {self.kind[1:].upper()} video (yuv420p) needs an even width and height, "
                f"got {w}x{h}; use e.g. {w + w % 2}x{h + h % 2}"
            )
        from ..mesh.io import check_output

        folder = check_output(self.path, "file")
        import imageio_ffmpeg

        codec, params = _CODECS[self.kind]
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=self.kind, dir=folder)
        os.close(fd)
        self._tmp = Path(tmp)
        self._gen = imageio_ffmpeg.write_frames(
            str(self._tmp),
            self.size,
            fps=self.fps,
            codec=codec,
            pix_fmt_out="pal8" if self.kind == ".gif" else "yuv420p",
            quality=None,
            macro_block_size=1,  # never resize: the caller chose the size
            ffmpeg_log_level="error",
            output_params=params + ["-y"],
        )
        try:
            self._gen.send(None)  # start ffmpeg
        except Exception as exc:
            self._cleanup()
            raise MultimorphError(f"{self.path}: ffmpeg did not start ({exc})") from None

    def write(self, image: np.ndarray) -> None:
        """Append one (H, W, 3) uint8 frame (an RGBA frame is written as PNG to a folder only)."""
        image = np.asarray(image)
        w, h = self.size
        if image.dtype != np.uint8 or image.shape[:2] != (h, w) or image.ndim != 3:
            raise MultimorphError(f"{self.path}: frames must be ({h}, {w}, 3) uint8 images, got {image.dtype} {image.shape}")
        if self.kind == "frames":
            write_png(self.path / f"frame_{self.count:05d}.png", image)
        else:
            if image.shape[2] != 3:
                raise MultimorphError(f"{self.path}: video frames have no transparency; render on an opaque background")
            try:
                self._gen.send(np.ascontiguousarray(image))
            except (OSError, RuntimeError, StopIteration) as exc:
                self._cleanup()
                raise MultimorphError(f"{self.path}: ffmpeg failed ({exc})") from None
        self.count += 1

    def close(self, ok: bool = True) -> None:
        """Finish the file (ok) or throw it away (not ok, or no frame written)."""
        if self.kind == "frames":
            if ok:  # frames of an earlier, longer run would be mistaken for part of this one
                for stale in self.path.glob("frame_*.png"):
                    tail = stale.stem[6:]
                    if tail.isdigit() and int(tail) >= self.count:
                        stale.unlink()
            return
        if self._gen is None:
            return
        gen, self._gen = self._gen, None
        try:
            gen.close()  # waits for ffmpeg to finish the file
        except Exception as exc:
            ok = False
            error = exc
        else:
            error = None
        if ok and self.count == 0:
            self._cleanup()
            raise MultimorphError(f"{self.path}: no frames to write")
        if not ok:
            self._cleanup()
            if error is not None:
                raise MultimorphError(f"{self.path}: ffmpeg failed ({error})") from None
            return
        try:
            os.chmod(self._tmp, 0o666 & ~_umask())
            os.replace(self._tmp, self.path)
        except OSError as exc:
            self._cleanup()
            raise MultimorphError(f"{self.path}: cannot be written ({exc.strerror or exc})") from None

    def _cleanup(self):
        if self._gen is not None:
            gen, self._gen = self._gen, None
            try:
                gen.close()
            except Exception:
                pass
        if self._tmp is not None and self._tmp.exists():
            self._tmp.unlink()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close(ok=exc_type is None)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_video(path, frames, fps: float = 30.0, size=None, progress=None, total: int | None = None) -> int:
    """Write an iterable of (H, W, 3) uint8 frames to path (.mp4, .webm, .gif or a folder) at fps.
    size (W, H) defaults to the first frame's. progress: None, True (tqdm) or callable(done,
    total). Returns the number of frames written."""
    it = iter(frames)
    try:
        first = next(it)
    except StopIteration:
        raise MultimorphError(f"{path}: no frames to write") from None
    if size is None:
        size = (first.shape[1], first.shape[0])
    bar = _Progress(progress, total, Path(path).name)
    try:
        with VideoWriter(path, size, fps) as out:
            out.write(first)
            bar.step()
            for image in it:
                out.write(image)
                bar.step()
            return out.count
    finally:
        bar.close()


def render_animation(
    path,
    morphset,
    keys,
    *,
    fps: float = 30.0,
    size=(1280, 720),
    method: str = "relative",
    use_base_weight: bool = False,
    view=DEFAULT_VIEW,
    turntable: float = 0.0,
    wireframe: bool | float = False,
    color=DEFAULT_COLOR,
    background=DEFAULT_BACKGROUND,
    wire_color=WIRE_COLOR,
    crease: float = 30.0,
    samples: int = 0,
    progress=None,
    blend=None,
) -> dict:
    """Blend and render every frame of the animation `keys` (Keyframes) over `morphset`
    (MorphSet) and write them to path (.mp4, .webm, .gif or a frames folder). Frames are at
    keys.frame_times(fps); the camera is framed once on all shapes and stays still, or with
    turntable = T spins T times round the vertical axis over the clip. samples: multisampling
    (0 by default: llvmpipe draws 4x multisampled frames about 1.5x slower). blend: a function
    weights (N,) -> V (n, 3), by default multimorph.blend's `method`. Returns a summary dict."""
    from ..animate.play import blender, check_keys, frame_points

    check_keys(keys, morphset, str(path))
    size, view = parse_size(size), parse_view(view)
    kind = output_kind(path)
    if kind != "frames" and parse_color(background)[3] < 1:
        raise MultimorphError(f"{path}: video has no transparency; give an opaque background (or a folder for PNG frames)")
    if not np.isfinite(turntable):
        raise MultimorphError(f"turntable {turntable}: give a number of turns")
    times = keys.frame_times(fps)
    weights = keys.at(times)
    blend = blend or blender(morphset, method, use_base_weight)
    points = frame_points(morphset.P)
    if turntable:
        # the union of the shapes turned every 10 degrees: one framing for every azimuth
        c = (points.min(axis=0) + points.max(axis=0)) / 2
        a = np.radians(np.arange(0, 360, 10))[:, None]
        x, z = points[:, 0] - c[0], points[:, 2] - c[2]
        points = np.stack(
            [c[0] + x * np.cos(a) + z * np.sin(a), np.broadcast_to(points[:, 1], (len(a), len(points))),
             c[2] - x * np.sin(a) + z * np.cos(a)], axis=2
        ).reshape(-1, 3)
    bar = _Progress(progress, len(times), Path(path).name)
    try:
        renderer = shared_renderer(samples)

        def frames():  # blended lazily: the renderer computes the next frame while drawing one
            for i, w in enumerate(weights):
                yield blend(w), {"view": (view[0] + 360.0 * turntable * i / len(times), view[1])}

        with VideoWriter(path, size, fps) as out:
            for image in renderer.render_frames(
                frames(), morphset.F, size=size, frame=points, color=color, background=background,
                wireframe=wireframe, wire_color=wire_color, crease=crease,
            ):
                out.write(image)
                bar.step()
    finally:
        bar.close()
    return {
        "output": str(path),
        "kind": kind,
        "frames": len(times),
        "fps": float(fps),
        "size": list(size),
        "seconds": float(keys.duration),
        "method": method,
        "turntable": float(turntable),
    }
