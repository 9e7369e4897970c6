"""Offscreen rendering: the picture of a real mesh matches its silhouette, options do what they say."""

import imageio.v3 as iio
import numpy as np
import pytest

from conftest import MESHES
from multimorph import read
from multimorph.errors import MultimorphError
from multimorph.mesh.normals import corner_normals
from multimorph.render import Renderer, camera, parse_color, parse_size, parse_view, render_file, write_png
from multimorph.render.raster import CreaseNormals, closed_oriented

LION = MESHES / "blendsets" / "sumner-lion-poses" / "lion-reference.obj"
FACE = MESHES / "blendsets" / "ict-face" / "jawOpen.obj"
W, H = 200, 150


@pytest.fixture(scope="module")
def lion():
    return read(LION)


@pytest.fixture(scope="module")
def renderer():
    with Renderer((W, H), samples=0) as r:  # no multisampling: a pure coverage mask
        yield r


def project(V, M, size):
    """Pixel coordinates (k, 2) (x right, y down, pixel centres at +0.5) of points V under M."""
    w, h = size
    clip = np.c_[V, np.ones(len(V))] @ M.T
    ndc = clip[:, :2] / clip[:, 3:4]
    return np.c_[(ndc[:, 0] + 1) / 2 * w, (1 - ndc[:, 1]) / 2 * h]


def silhouette(V, F, M, size):
    """Coverage of pixel centres by the projected triangles, rasterized in numpy (an independent
    reference): edge functions over each face's bounding box, all faces at once over a window
    of K x K pixels, the few larger faces one by one."""
    w, h = size
    X = project(V, M, size)
    T = X[F]  # (m, 3, 2)
    lo = np.floor(T.min(axis=1) - 0.5).astype(int)
    ext = np.ceil(T.max(axis=1) + 0.5).astype(int) - lo + 1
    mask = np.zeros((h, w), dtype=bool)

    def cover(T, lo, k):
        off = np.arange(k)
        px = lo[:, 0, None, None] + off[None, None, :] + 0.5  # (f, k, k), columns
        py = lo[:, 1, None, None] + off[None, :, None] + 0.5  # rows
        px, py = np.broadcast_arrays(px, py)
        a, b, c = (T[:, i, None, None, :] for i in range(3))

        def edge(p, q):
            return (q[..., 0] - p[..., 0]) * (py - p[..., 1]) - (q[..., 1] - p[..., 1]) * (px - p[..., 0])

        e0, e1, e2 = edge(a, b), edge(b, c), edge(c, a)
        inside = ((e0 >= 0) & (e1 >= 0) & (e2 >= 0)) | ((e0 <= 0) & (e1 <= 0) & (e2 <= 0))
        ix, iy = np.floor(px).astype(int), np.floor(py).astype(int)
        ok = inside & (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        mask[iy[ok], ix[ok]] = True

    K = 8
    small = (ext <= K).all(axis=1)
    cover(T[small], lo[small], K)
    for i in np.flatnonzero(~small):  # the few big faces, one at a time
        cover(T[i : i + 1], lo[i : i + 1], int(ext[i].max()))
    return mask


@pytest.mark.parametrize("view", [(30.0, 20.0), (0.0, 0.0), (-120.0, 45.0), (90.0, -30.0)])
def test_render_matches_the_silhouette_of_the_mesh(lion, renderer, view):
    V, F = lion
    image = renderer.render(V, F, view=view, background="black", color="white")
    assert image.shape == (H, W, 3) and image.dtype == np.uint8
    drawn = image.any(axis=2)
    expect = silhouette(V, F, camera(V, view, (W, H)), (W, H))
    iou = (drawn & expect).sum() / (drawn | expect).sum()
    assert iou > 0.97, iou
    assert 0.05 < drawn.mean() < 0.9  # not blank, not all mesh
    lum = image[drawn].astype(float).mean(axis=1)
    assert lum.std() > 10  # shaded, not a flat fill


def test_framing_is_tight_and_centred(lion):
    V, _ = lion
    for view in [(30, 20), (200, -60)]:
        X = project(V, camera(V, view, (W, H)), (W, H))
        lo, hi = X.min(axis=0), X.max(axis=0)
        assert (lo >= 0.05 * np.array([W, H]) - 1e-6).all() and (hi <= 0.95 * np.array([W, H]) + 1e-6).all()
        gap = np.minimum(lo, np.array([W, H]) - hi)
        assert np.isclose(gap, 0.05 * np.array([W, H]), atol=1e-6).any()  # touches the margin on one axis
        assert np.allclose(lo + hi, [W, H], atol=1e-6 * W)  # centred on both axes
    # 'sphere' keeps one distance from the box centre whatever the azimuth, and everything fits
    centre = (V.min(axis=0) + V.max(axis=0)) / 2
    dists = []
    for az in range(0, 360, 30):
        _, view_m = camera(V, (az, 10), (W, H), fit="sphere", _parts=True)
        eye = -view_m[:3, :3].T @ view_m[:3, 3]
        dists.append(np.linalg.norm(eye - centre))
        X = project(V, camera(V, (az, 10), (W, H), fit="sphere"), (W, H))
        assert (X >= 0).all() and (X <= [W, H]).all()
    assert np.ptp(dists) < 1e-9 * dists[0]


def test_shading_follows_the_lights(renderer):
    # a sphere seen from the front: its middle faces the head light, its lower right rim faces away
    u, v = np.meshgrid(np.linspace(0, np.pi, 40), np.linspace(0, 2 * np.pi, 80, endpoint=False), indexing="ij")
    V = np.stack([np.sin(u) * np.cos(v), np.cos(u), np.sin(u) * np.sin(v)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(39), np.arange(80), indexing="ij")
    a, b = i * 80 + j, i * 80 + (j + 1) % 80
    F = np.concatenate([np.stack([a, a + 80, b], -1).reshape(-1, 3), np.stack([b, a + 80, b + 80], -1).reshape(-1, 3)])
    image = renderer.render(V, F, view=(0, 0), background="black", color="white").astype(float).mean(axis=2)
    mask = image > 0
    ys, xs = np.nonzero(mask)
    cy, cx = int(ys.mean()), int(xs.mean())
    r = (xs.max() - xs.min()) / 2
    rim = image[int(cy + 0.6 * r), int(cx + 0.6 * r)]
    assert image[cy, cx] > rim + 40
    assert image[int(cy - 0.4 * r), int(cx - 0.4 * r)] > rim  # the key light comes from the upper left


def test_wireframe_draws_edges_inside_the_same_silhouette(lion, renderer):
    V, F = lion
    plain = renderer.render(V, F, background="black", color="white")
    wire = renderer.render(V, F, background="black", color="white", wireframe=True, wire_color="#ff0000")
    assert np.array_equal(plain.any(axis=2), wire.any(axis=2))
    red = (wire[..., 0] > 150) & (wire[..., 1] < 80) & (wire[..., 2] < 80)
    assert red.sum() > 0.05 * plain.any(axis=2).sum()
    assert not ((plain[..., 0] > 150) & (plain[..., 1] < 80)).any()


def test_colour_background_and_transparency(lion, renderer):
    V, F = lion
    image = renderer.render(V, F, background="#336699", color="red")
    mesh = silhouette(V, F, camera(V, (30, 20), (W, H)), (W, H))
    far = ~mesh
    assert (image[far] == [0x33, 0x66, 0x99]).all(axis=1).mean() > 0.99
    inside = image[mesh].astype(int)
    assert (inside[:, 0] > inside[:, 1] + 30).mean() > 0.95  # red mesh
    rgba = renderer.render(V, F, background="transparent")
    assert rgba.shape == (H, W, 4)
    assert (rgba[..., 3][far] == 0).mean() > 0.99 and (rgba[..., 3][mesh] == 255).mean() > 0.97


def test_sizes_change_and_png_round_trips(lion, renderer, tmp_path):
    V, F = lion
    small = renderer.render(V, F, size=(64, 48))
    assert small.shape == (48, 64, 3)
    back = renderer.render(V, F, size=(W, H))
    assert back.shape == (H, W, 3)
    write_png(tmp_path / "lion.png", back)
    assert np.array_equal(iio.imread(tmp_path / "lion.png"), back)


def test_multisampling_smooths_edges_only(lion):
    V, F = lion
    with Renderer((W, H), samples=4) as r:
        image = r.render(V, F, background="black", color="white")
    expect = silhouette(V, F, camera(V, (30, 20), (W, H)), (W, H))
    drawn = image.any(axis=2)
    assert (drawn & expect).sum() / (drawn | expect).sum() > 0.95


def test_bad_arguments_are_refused(lion, renderer):
    V, F = lion
    for text, message in [("1280", "WIDTHxHEIGHT"), ("0x10", "1 to"), ("99999x10", "1 to 8192"),
                          ("100000x100000", "size 100000x100000: width and height must be 1 to 8192"),
                          ("12x", "WIDTHxHEIGHT"), ("1" * 13 + "x10", "WIDTHxHEIGHT")]:
        with pytest.raises(MultimorphError, match=message):
            parse_size(text)
    assert parse_size("640x480") == (640, 480)
    with pytest.raises(MultimorphError, match="AZIMUTH,ELEVATION"):
        parse_view("30")
    with pytest.raises(MultimorphError, match="-90 to 90"):
        parse_view("0,95")
    assert parse_view("-30, 15") == (-30.0, 15.0)
    assert parse_color("#ff000080") == (1.0, 0.0, 0.0, 128 / 255)
    assert parse_color("0.5,0.25,1") == (0.5, 0.25, 1.0, 1.0)
    assert parse_color("#abc") == parse_color("#aabbcc")
    with pytest.raises(MultimorphError, match="colour 'mauve-ish'"):
        parse_color("mauve-ish")
    with pytest.raises(MultimorphError, match="in \\[0, 1\\]"):
        parse_color("2,0,0")
    with pytest.raises(MultimorphError, match="outside"):
        renderer.render(V, F + 1)
    with pytest.raises(MultimorphError, match="NaN"):
        renderer.render(np.where(np.arange(len(V))[:, None] == 3, np.nan, V), F)
    with pytest.raises(MultimorphError, match="normals of shape"):
        renderer.render(V, F, normals=np.zeros((7, 3)))
    r = Renderer((8, 8))
    r.close()
    with pytest.raises(MultimorphError, match="closed"):
        r.render(V, F)


def test_an_inside_out_mesh_and_an_open_mesh_show_their_silhouettes(lion, renderer):
    V, F = lion
    inside_out = F[:, ::-1]  # closed, oriented inwards: the front faces are the ones to cull
    image = renderer.render(V, inside_out, background="black", color="white")
    expect = silhouette(V, F, camera(V, (30, 20), (W, H)), (W, H))
    drawn = image.any(axis=2)
    assert (drawn & expect).sum() / (drawn | expect).sum() > 0.97
    V2, F2 = read(FACE)  # open, many pieces: both sides drawn
    for view in [(0, 0), (180, 0)]:  # the front, and the back where the inside of the mask shows
        image = renderer.render(V2, F2, view=view, background="black", color="white")
        expect = silhouette(V2, F2, camera(V2, view, (W, H)), (W, H))
        drawn = image.any(axis=2)
        assert (drawn & expect).sum() / (drawn | expect).sum() > 0.97


def test_closed_and_oriented():
    V, F = read(LION)
    assert closed_oriented(F, len(V))
    assert closed_oriented(F[:, ::-1], len(V))
    G = F.copy()
    G[7] = G[7, ::-1]  # one face turned over
    assert not closed_oriented(G, len(V))
    assert not closed_oriented(F[1:], len(V))  # a hole
    V2, F2 = read(FACE)
    assert not closed_oriented(F2, len(V2))


@pytest.mark.parametrize("name", ["blendsets/sumner-lion-poses/lion-01.obj", "bad/cow.obj", "bad/teapot.obj",
                                  "bad/bob_tri.obj", "blendsets/ict-face/jawOpen.obj"])
def test_crease_normals_for_animation_match_multimorph_blend(name):
    V, F = read(MESHES / name)
    for crease in (30.0, 5.0, 90.0):
        fast = CreaseNormals(F, crease)
        assert np.abs(fast(V) - corner_normals(V, F, crease)).max() < 1e-6
    # a moved shape with the same faces: the set-up is reused
    rng = np.random.default_rng(1)
    V2 = V + rng.normal(scale=0.02 * np.ptp(V, axis=0).max(), size=V.shape)
    assert np.abs(fast(V2) - corner_normals(V2, F, 90.0)).max() < 1e-6


def test_crease_normals_on_a_cube_and_with_degenerate_faces():
    V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    F = np.array([[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads])
    N = CreaseNormals(F, 30.0)(V)
    face = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    face /= np.linalg.norm(face, axis=1, keepdims=True)
    assert np.abs(N - face[:, None, :]).max() < 1e-7  # sharp: every corner has its face's normal
    smooth = CreaseNormals(F, 100.0)(V)
    assert np.allclose(smooth, ((V - 0.5) / np.linalg.norm(V - 0.5, axis=1, keepdims=True))[F], atol=1e-6)
    # a zero-area face (a repeated vertex) takes its vertices' normals; the others are untouched
    F2 = np.vstack([F, [[0, 0, 1]]])
    assert np.abs(CreaseNormals(F2, 30.0)(V) - corner_normals(V, F2, 30.0)).max() < 1e-6


def test_render_frames_pipelines_the_same_pictures(lion, renderer):
    V, F = lion
    views = [(0, 0), (40, 10), (80, 20)]
    one_by_one = [renderer.render(V * s, F, view=v) for s, v in zip((1, 1.1, 0.9), views)]
    streamed = list(renderer.render_frames(((V * s, {"view": v}) for s, v in zip((1, 1.1, 0.9), views)), F))
    assert len(streamed) == 3
    assert all(np.array_equal(a, b) for a, b in zip(one_by_one, streamed))


def test_render_file_writes_the_png_the_command_asks_for(tmp_path):
    out = tmp_path / "lion.png"
    summary = render_file(LION, out, size="120x90", view="0,0", wireframe=True, background="transparent")
    image = iio.imread(out)
    assert image.shape == (90, 120, 4) and summary["faces"] == 9996 and summary["view"] == [0.0, 0.0]
    assert 0 < (image[..., 3] > 0).mean() < 1
    with pytest.raises(MultimorphError, match="name the output"):
        render_file(LION, tmp_path / "lion.jpg")
