"""Keyframed weights: keys (time in seconds, one weight per shape) and their interpolation.

Interpolations:

- ``linear`` (the original's): straight lines between keys.
- ``step``: a key's weights hold until the next key.
- ``smooth``: a C1 piecewise cubic Hermite curve through the keys. Every key k has one tangent
  *vector* m_k = a_k * c_k, where c_k = (w_{k+1} - w_{k-1}) / (t_{k+1} - t_{k-1}) is the
  Catmull-Rom tangent (zero at the first and the last key) and a_k in [0, 1] is one scalar for
  all components, the largest for which every component j satisfies the Fritsch-Carlson box
  condition on both intervals next to key k: m_kj = 0, or m_kj has the sign of the interval's
  secant d_j and |m_kj| <= 3 |d_j|. Hence:

  * each component is monotone on every interval (Fritsch & Carlson 1980: tangent ratios in
    [0, 3] give a monotone cubic), so it stays between its two neighbouring key values: no
    overshoot, and weights whose keys are non-negative stay non-negative;
  * the curve is affine in the keys and tangents, and the tangents of keys whose weights all sum
    to the same s sum to 0 (differences of such keys), so the interpolated weights sum to s
    exactly, at every time (a per-component limiter, as in scipy's PCHIP, would break this);
  * where some component peaks or is flat at a key (one-hot keys: every key), a_k = 0 and the
    curve eases in and out of that key: (1 - e) w_k + e w_{k+1} with e = 3u^2 - 2u^3.

  In glTF terms this is a CUBICSPLINE sampler whose in- and out-tangents are both m_k.

Times outside the keys clamp to the first or last key.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MultimorphError

INTERPOLATIONS = ("linear", "step", "smooth")
MAX_FRAMES = 100_000  # frames of a video or a baked export: 55 minutes at 30 fps
MAX_FPS = 1000.0  # frame rate of a video or a baked export


def check_frame_rate(fps, source) -> float:
    """fps as a float; MultimorphError naming `source` unless it is above 0 and at most MAX_FPS."""
    if not (np.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise MultimorphError(f"{source}: the frame rate must be above 0 and at most {MAX_FPS:g}, got {fps}")
    return float(fps)


@dataclass(frozen=True, eq=False)
class Keyframes:
    """Keys sorted by time: times (K,) float64 seconds, strictly increasing; weights (K, N)
    float64, one row per key and one column per shape; interpolation one of INTERPOLATIONS;
    names None or N shape names (informational: an animation fits any N shapes)."""

    times: np.ndarray
    weights: np.ndarray
    interpolation: str = "linear"
    names: tuple | None = None

    def __post_init__(self):
        where = "keyframes"
        try:
            times = np.array(self.times, dtype=np.float64).reshape(-1)
            weights = np.array(self.weights, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise MultimorphError(f"{where}: times and weights must be numbers ({exc})") from None
        if weights.ndim == 1 and len(times) == 1:
            weights = weights[None]
        if weights.ndim != 2 or len(weights) != len(times):
            raise MultimorphError(
                f"{where}: {len(times)} times but weights of shape {weights.shape}; "
                "give one row of weights per key"
            )
        if len(times) == 0:
            raise MultimorphError(f"{where}: no keys")
        if weights.shape[1] == 0:
            raise MultimorphError(f"{where}: the keys have no weights; give one weight per shape")
        if not np.isfinite(times).all():
            raise MultimorphError(f"{where}: a key time is NaN or infinite")
        if not np.isfinite(weights).all():
            k = int(np.flatnonzero(~np.isfinite(weights).all(axis=1))[0])
            raise MultimorphError(f"{where}: the key at {times[k]:g} s has a NaN or infinite weight")
        order = np.argsort(times, kind="stable")
        times, weights = times[order], weights[order]
        same = np.flatnonzero(np.diff(times) == 0)
        if len(same):
            raise MultimorphError(
                f"{where}: two keys at time {times[same[0]]:g} s; every key needs its own time"
            )
        if self.interpolation not in INTERPOLATIONS:
            raise MultimorphError(
                f"{where}: unknown interpolation '{self.interpolation}'; use one of {', '.join(INTERPOLATIONS)}"
            )
        names = None
        if self.names is not None:
            names = tuple(str(x) for x in self.names)
            if len(names) != weights.shape[1]:
                raise MultimorphError(
                    f"{where}: {len(names)} object names for {weights.shape[1]} weights per key"
                )
        times.setflags(write=False)
        weights.setflags(write=False)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "names", names)

    def __eq__(self, other):
        if not isinstance(other, Keyframes):
            return NotImplemented
        return (
            self.interpolation == other.interpolation
            and self.names == other.names
            and np.array_equal(self.times, other.times)
            and np.array_equal(self.weights, other.weights)
        )

    __hash__ = None

    @property
    def objects(self) -> int:
        """N, the number of shapes (weights per key)."""
        return self.weights.shape[1]

    @property
    def start(self) -> float:
        return float(self.times[0])

    @property
    def end(self) -> float:
        return float(self.times[-1])

    @property
    def duration(self) -> float:
        """Seconds from the first key to the last."""
        return self.end - self.start

    def check_playable(self, where: str = "keyframes") -> None:
        """Raise unless there are at least two keys (one key is a pose, not an animation)."""
        if len(self.times) < 2:
            raise MultimorphError(
                f"{where}: an animation needs at least two keys, this one has {len(self.times)}; add a key"
            )

    def check_objects(self, n: int, where: str = "keyframes") -> None:
        """Raise unless the keys have one weight per shape of n shapes in use."""
        if self.objects != n:
            raise MultimorphError(
                f"{where}: the animation has {self.objects} weights per key but {n} shapes are in use; "
                f"give {self.objects} shapes or an animation made for {n}"
            )

    def tangents(self) -> np.ndarray:
        """(K, N) tangents of the smooth curve in weight per second (see the module docstring);
        zero for linear and step, whose curves are not Hermite splines."""
        if self.interpolation != "smooth":
            return np.zeros_like(self.weights)
        return smooth_tangents(self.times, self.weights)

    def at(self, t) -> np.ndarray:
        """Weights at time(s) t in seconds: (N,) for a scalar t, (T, N) for an array (T,)."""
        self.check_playable()
        t = np.asarray(t, dtype=np.float64)
        w = interpolate(self.times, self.weights, t.reshape(-1), self.interpolation)
        return w[0] if t.ndim == 0 else w

    def frame_times(self, fps: float) -> np.ndarray:
        """(T,) times of the frames of a video at fps frames per second (`check_frame_rate`): start
        + i / fps for i = 0 .. round(duration * fps), so both the first and the last key are frames."""
        self.check_playable()
        fps = check_frame_rate(fps, "keyframes")
        frames = self.duration * fps + 1  # may be inf for keys 1e308 s apart
        if not frames <= MAX_FRAMES + 0.5:
            raise MultimorphError(f"keyframes: {self.duration:g} s at {fps:g} fps would be {frames:.0f} frames, more than "
                                  f"the {MAX_FRAMES} allowed; shorten the animation or lower the frame rate")
        count = int(round(self.duration * fps)) + 1
        return self.start + np.arange(count) / fps


def smooth_tangents(times: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(K, N) limited Catmull-Rom tangent vectors (weight per second) of keys at times (K,) with
    weights (K, N): one scalar limiter per key keeps every component monotone between keys."""
    K = len(times)
    m = np.zeros_like(weights)
    if K < 3:
        return m
    h = np.diff(times)
    d = np.diff(weights, axis=0) / h[:, None]  # (K-1, N) secants
    c = (weights[2:] - weights[:-2]) / (times[2:] - times[:-2])[:, None]  # interior keys
    scale = np.ones(K - 2)
    for side in (d[:-1], d[1:]):  # the interval before and the one after each interior key
        nz = c != 0
        wrong = nz & ((side == 0) | (np.sign(side) != np.sign(c)))
        ratio = np.where(nz & ~wrong, 3.0 * np.abs(side) / np.where(nz, np.abs(c), 1.0), np.inf)
        limit = np.where(wrong.any(axis=1), 0.0, ratio.min(axis=1, initial=np.inf))
        scale = np.minimum(scale, limit)
    m[1:-1] = c * scale[:, None]
    return m


def interpolate(times: np.ndarray, weights: np.ndarray, t: np.ndarray, interpolation: str) -> np.ndarray:
    """(T, N) weights at times t (T,) from keys at sorted unique times (K,), weights (K, N).
    Times before the first or after the last key take that key's weights."""
    times = np.asarray(times, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    t = np.clip(np.asarray(t, dtype=np.float64), times[0], times[-1])
    if len(times) == 1:
        return np.repeat(weights, len(t), axis=0)
    # interval k holds times[k] <= t < times[k+1]; the last key's time belongs to the last interval
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    if interpolation == "step":
        return weights[np.where(t >= times[-1], len(times) - 1, k)].copy()
    h = times[k + 1] - times[k]
    u = ((t - times[k]) / h)[:, None]
    w0, w1 = weights[k], weights[k + 1]
    lo, hi = np.minimum(w0, w1), np.maximum(w0, w1)
    if interpolation == "linear":
        return np.clip(w0 + u * (w1 - w0), lo, hi)
    if interpolation != "smooth":
        raise MultimorphError(
            f"keyframes: unknown interpolation '{interpolation}'; use one of {', '.join(INTERPOLATIONS)}"
        )
    m = smooth_tangents(times, weights)
    u2, u3 = u * u, u * u * u
    e = 3 * u2 - 2 * u3  # h01; h00 = 1 - e
    w = w0 + e * (w1 - w0) + (u3 - 2 * u2 + u) * h[:, None] * m[k] + (u3 - u2) * h[:, None] * m[k + 1]
    # the bound holds exactly in real arithmetic; clipping removes rounding's last-bit overshoot
    return np.clip(w, lo, hi)
