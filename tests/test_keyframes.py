"""Keyframes: validation, and the properties of linear, step and smooth interpolation."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from multimorph.animate import Keyframes, interpolate
from multimorph.errors import MultimorphError


@st.composite
def simplex_keys(draw, min_keys=2, max_keys=7, max_objects=5):
    """Random keys: strictly increasing times, weights >= 0 summing to 1 (some one-hot, some with
    exact zeros, some spread)."""
    k = draw(st.integers(min_keys, max_keys))
    n = draw(st.integers(1, max_objects))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    gaps = rng.uniform(0.05, 3.0, size=k)
    times = np.cumsum(gaps) - gaps[0] + rng.uniform(-2, 2)
    W = rng.dirichlet(np.full(n, rng.choice([0.2, 1.0, 5.0])), size=k)
    W[rng.random((k, n)) < 0.25] = 0.0  # exact zeros, where overshoot would show as negatives
    onehot = rng.random(k) < 0.3
    W[onehot] = np.eye(n)[rng.integers(0, n, size=int(onehot.sum()))]
    W[W.sum(axis=1) == 0] = np.eye(n)[0]
    W /= W.sum(axis=1, keepdims=True)
    return times, W


def _dense(times, per_interval=40):
    """Times inside every interval (not the keys), with their interval index."""
    u = (np.arange(per_interval) + 0.5) / per_interval
    t = (times[:-1, None] + u[None] * np.diff(times)[:, None]).ravel()
    return t, np.repeat(np.arange(len(times) - 1), per_interval)


@settings(max_examples=40, deadline=None)
@given(simplex_keys(), st.sampled_from(["linear", "step", "smooth"]))
def test_every_interpolation_passes_through_the_keys(keys, interpolation):
    times, W = keys
    k = Keyframes(times, W, interpolation)
    assert np.allclose(k.at(times), W, rtol=0, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(simplex_keys())
def test_smooth_keeps_the_sum_stays_non_negative_and_never_overshoots(keys):
    times, W = keys
    k = Keyframes(times, W, "smooth")
    t, seg = _dense(times)
    w = k.at(t)
    assert np.abs(w.sum(axis=1) - 1.0).max() < 1e-12
    assert (w >= 0).all()
    lo = np.minimum(W[seg], W[seg + 1])
    hi = np.maximum(W[seg], W[seg + 1])
    assert (w >= lo).all() and (w <= hi).all()  # between its two keys: no overshoot
    # monotone on every interval: consecutive samples never move against the secant
    step = np.diff(w, axis=0)
    same = seg[1:] == seg[:-1]
    secant = (W[seg + 1] - W[seg])[1:]
    assert (step[same] * np.sign(secant[same]) >= -1e-15).all()
    assert (np.abs(step[same][secant[same] == 0]) <= 1e-15).all()


@settings(max_examples=40, deadline=None)
@given(simplex_keys(min_keys=3))
def test_smooth_is_c1_with_the_reported_tangents(keys):
    times, W = keys
    k = Keyframes(times, W, "smooth")
    m = k.tangents()
    eps = 1e-6 * np.diff(times).min()
    for j in range(1, len(times) - 1):  # few keys: a loop over keys, not over data
        left = (k.at(times[j]) - k.at(times[j] - eps)) / eps
        right = (k.at(times[j] + eps) - k.at(times[j])) / eps
        assert np.allclose(left, m[j], atol=1e-4 * (1 + np.abs(m[j]).max()))
        assert np.allclose(right, m[j], atol=1e-4 * (1 + np.abs(m[j]).max()))
    assert np.abs(m.sum(axis=1)).max() < 1e-9  # tangents of keys with one sum sum to 0
    assert (m[0] == 0).all() and (m[-1] == 0).all()


@settings(max_examples=40, deadline=None)
@given(simplex_keys())
def test_linear_and_step_against_direct_formulas(keys):
    times, W = keys
    t, seg = _dense(times, 7)
    u = ((t - times[seg]) / (times[seg + 1] - times[seg]))[:, None]
    expect = (1 - u) * W[seg] + u * W[seg + 1]
    assert np.allclose(Keyframes(times, W, "linear").at(t), expect, rtol=0, atol=1e-12)
    assert np.array_equal(Keyframes(times, W, "step").at(t), W[seg])


def test_smooth_on_one_hot_keys_is_a_smoothstep_ease():
    times = np.array([0.0, 1.0, 3.0, 4.0])
    W = np.eye(3)[[0, 1, 2, 0]]
    k = Keyframes(times, W, "smooth")
    assert (k.tangents() == 0).all()  # every component peaks or is flat at every key
    t = np.array([0.25, 0.5, 1.5, 2.0, 3.9])
    seg = np.array([0, 0, 1, 1, 2])
    u = (t - times[seg]) / (times[seg + 1] - times[seg])
    e = (3 * u**2 - 2 * u**3)[:, None]
    assert np.allclose(k.at(t), (1 - e) * W[seg] + e * W[seg + 1], atol=1e-15)


def test_smooth_keeps_speed_through_a_key_on_a_steady_ramp():
    # weight 0 goes 0 -> 0.5 -> 1 at a steady rate: the curve does not stop at the middle key
    W = np.array([[0.0, 1.0], [0.5, 0.5], [1.0, 0.0]])
    k = Keyframes([0.0, 1.0, 2.0], W, "smooth")
    assert np.allclose(k.tangents()[1], [0.5, -0.5])
    # Hermite on [0, 1]: h01(.5) * 0.5 + h11(.5) * 1 s * 0.5/s = 0.5 * 0.5 - 0.125 * 0.5
    assert np.allclose(k.at(0.5), [0.1875, 0.8125], atol=1e-15)


def test_a_limited_tangent_still_moves_through_a_key():
    # weight 0 rises fast then slowly: the Catmull-Rom tangent (0.55 / 2 s = 0.275/s) exceeds 3x
    # the slow secant (3 * 0.05/s = 0.15/s), so it is scaled down to 0.15/s, not to 0
    W = np.array([[0.0, 1.0], [0.5, 0.5], [0.55, 0.45]])
    k = Keyframes([0.0, 1.0, 2.0], W, "smooth")
    assert np.allclose(k.tangents()[1], [0.15, -0.15])


def test_keys_are_sorted_and_the_ends_clamp():
    k = Keyframes([2.0, 0.0, 1.0], [[0, 1], [1, 0], [0.5, 0.5]])
    assert k.times.tolist() == [0.0, 1.0, 2.0]
    assert k.weights.tolist() == [[1, 0], [0.5, 0.5], [0, 1]]
    assert k.at(-5.0).tolist() == [1.0, 0.0]
    assert k.at(99.0).tolist() == [0.0, 1.0]
    assert k.at(np.array([0.5])).shape == (1, 2)


def test_duplicate_times_are_refused_clearly():
    with pytest.raises(MultimorphError, match=r"two keys at time 1\.5 s"):
        Keyframes([0.0, 1.5, 1.5], [[1, 0], [0, 1], [1, 0]])


def test_one_key_is_a_pose_not_an_animation():
    k = Keyframes([0.0], [[1.0, 0.0]])
    with pytest.raises(MultimorphError, match="at least two keys"):
        k.at(0.0)
    with pytest.raises(MultimorphError, match="at least two keys"):
        k.frame_times(30)


@pytest.mark.parametrize(
    "times, weights, interpolation, message",
    [
        ([0, 1], [[1, 0]], "linear", "2 times but weights"),
        ([0, np.nan], [[1], [0]], "linear", "NaN or infinite"),
        ([0, 1], [[1], [np.inf]], "linear", r"key at 1 s has a NaN"),
        ([0, 1], [[1], [0]], "cubic", "unknown interpolation 'cubic'"),
        ([], np.zeros((0, 2)), "linear", "no keys"),
    ],
)
def test_bad_keys_are_refused(times, weights, interpolation, message):
    with pytest.raises(MultimorphError, match=message):
        Keyframes(times, weights, interpolation)


def test_object_count_check_and_names():
    k = Keyframes([0, 1], [[1, 0, 0], [0, 1, 0]], names=["a", "b", "c"])
    k.check_objects(3)
    with pytest.raises(MultimorphError, match="3 weights per key but 4 shapes are in use"):
        k.check_objects(4)
    with pytest.raises(MultimorphError, match="2 object names for 3 weights"):
        Keyframes([0, 1], [[1, 0, 0], [0, 1, 0]], names=["a", "b"])


def test_frame_times_include_both_ends():
    k = Keyframes([0.5, 2.5], [[1, 0], [0, 1]])
    t = k.frame_times(30)
    assert len(t) == 61 and t[0] == 0.5 and abs(t[-1] - 2.5) < 1e-12
    assert np.allclose(np.diff(t), 1 / 30)
    for fps in (0, -30, np.nan, 1e4):  # the bounds of every video and baked export (check_frame_rate)
        with pytest.raises(MultimorphError, match="keyframes: the frame rate must be above 0 and at most 1000"):
            k.frame_times(fps)
    # a mistaken time ran animate for days (1e6 s), or overflowed (1e308 s: OverflowError)
    from multimorph.animate.keyframes import MAX_FRAMES

    assert len(Keyframes([0, (MAX_FRAMES - 1) / 30], [[1, 0], [0, 1]]).frame_times(30)) == MAX_FRAMES
    for end, frames in [(MAX_FRAMES / 30, "100001"), (1e6, "30000001"), (1e308, "inf")]:
        with pytest.raises(MultimorphError, match=f"would be {frames} frames, more than the {MAX_FRAMES} allowed"):
            Keyframes([0, end], [[1, 0], [0, 1]]).frame_times(30)


def test_interpolate_function_matches_the_class():
    times, W = np.array([0.0, 1.0, 2.5]), np.array([[1.0, 0.0], [0.2, 0.8], [0.0, 1.0]])
    t = np.linspace(-1, 3, 17)
    for how in ("linear", "step", "smooth"):
        assert np.array_equal(interpolate(times, W, t, how), Keyframes(times, W, how).at(t))
