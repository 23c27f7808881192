"""results.export and results.render: file round trips and render checks on small synthetic scenes."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from results.export import (
    STEP_COLUMNS,
    read_ply_vertex_property,
    read_steps_parquet,
    thickness_colors,
    write_json,
    write_mesh_ply,
    write_shotcrete_ply,
    write_steps_parquet,
)
from results.render import ZERO_COLOR, render_heightmap_png, render_profile_png
from shotsim.scene import Scene

trimesh = pytest.importorskip("trimesh")


def _grid_faces(n_a: int, n_b: int) -> np.ndarray:
    idx = np.arange(n_a * n_b).reshape(n_a, n_b)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    return np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                           np.stack([a, c, d], -1).reshape(-1, 3)]).astype(np.int64)


def _wall_scene(with_floor: bool = True):
    """A flat wall patch x = 1.5 (y in [-1, 1], z in [0.5, 2]), axis through (x, z) = (0, 0); optionally a
    floor patch at z = 0 that the render must skip. Returns (scene, n_wall_faces)."""
    ny, nz = 21, 11
    Y, Z = np.meshgrid(np.linspace(-1, 1, ny), np.linspace(0.5, 2.0, nz), indexing="ij")
    wall_v = np.stack([np.full_like(Y, 1.5), Y, Z], -1).reshape(-1, 3)
    wall_f = _grid_faces(ny, nz)
    verts, faces = [wall_v], [wall_f]
    if with_floor:
        Y2, X2 = np.meshgrid(np.linspace(-1, 1, 5), np.linspace(0.3, 1.4, 4), indexing="ij")
        floor_v = np.stack([X2, Y2, np.zeros_like(X2)], -1).reshape(-1, 3)
        verts.append(floor_v)
        faces.append(_grid_faces(5, 4) + len(wall_v))
    V = np.concatenate(verts).astype(np.float64)
    F = np.concatenate(faces)
    scene = Scene(
        vertices=V, faces=F, vertex_normals_in=np.tile([-1.0, 0.0, 0.0], (len(V), 1)),
        chart_r=np.full((2, 2), 1.5, np.float32),
        chart_normal_in=np.tile(np.array([-1.0, 0.0, 0.0], np.float32), (2, 2, 1)),
        axis_xz=np.array([0.0, 0.0]), chart_theta0=0.0, chart_dtheta=0.1, chart_y0=-1.0, chart_dy=0.1,
        ground_z=0.0,
    )
    return scene, len(wall_f)


def _read_png(path):
    from matplotlib.image import imread

    return imread(path)      # (H, W, 3|4) float in [0, 1]


# ---------------------------------------------------------------------------------------------- Parquet
def test_steps_parquet_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    T = 37
    t = np.arange(1, T + 1) * 0.2
    tcp = rng.normal(size=(T, 3))
    ax = rng.normal(size=(T, 3))
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    nozzle = tcp - 1.5 * ax
    vol = rng.uniform(0, 8e-4, size=T)
    p = tmp_path / "steps.parquet"
    write_steps_parquet(p, t, tcp, ax, nozzle, vol)
    assert sorted(os.listdir(tmp_path)) == ["steps.parquet"]   # no temporary left behind

    import pyarrow.parquet as pq

    schema = pq.read_schema(p)
    assert tuple(schema.names) == STEP_COLUMNS == (
        "t_s", "tcp_x", "tcp_y", "tcp_z", "axis_x", "axis_y", "axis_z",
        "nozzle_x", "nozzle_y", "nozzle_z", "volume_m3")
    assert all(str(schema.field(n).type) == "double" for n in schema.names)

    d = read_steps_parquet(p)
    assert tuple(d) == STEP_COLUMNS
    np.testing.assert_array_equal(d["t_s"], t)
    np.testing.assert_array_equal(np.stack([d["tcp_x"], d["tcp_y"], d["tcp_z"]], 1), tcp)
    np.testing.assert_array_equal(np.stack([d["axis_x"], d["axis_y"], d["axis_z"]], 1), ax)
    np.testing.assert_array_equal(np.stack([d["nozzle_x"], d["nozzle_y"], d["nozzle_z"]], 1), nozzle)
    np.testing.assert_array_equal(d["volume_m3"], vol)


def test_steps_parquet_rejects_bad_shapes(tmp_path):
    with pytest.raises(ValueError):
        write_steps_parquet(tmp_path / "x.parquet", np.zeros(3), np.zeros((3, 3)), np.zeros((2, 3)),
                            np.zeros((3, 3)), np.zeros(3))
    assert not os.listdir(tmp_path)


# ---------------------------------------------------------------------------------------------- PLY
def test_mesh_ply_keeps_order(tmp_path):
    rng = np.random.default_rng(1)
    V = rng.uniform(-5, 5, size=(50, 3))
    F = rng.permutation(np.array([rng.choice(50, 3, replace=False) for _ in range(80)]))
    F = np.concatenate([F, F[:3]])          # duplicate faces must survive too (process=False)
    p = tmp_path / "mesh.ply"
    write_mesh_ply(p, V, F)
    with open(p, "rb") as f:
        assert b"binary_little_endian" in f.read(200)
    m = trimesh.load(p, process=False)
    np.testing.assert_array_equal(m.faces, F)
    np.testing.assert_allclose(m.vertices, V.astype(np.float32), rtol=0, atol=1e-6)


def test_thickness_colors_basic():
    c = thickness_colors(np.array([0.0, 0.01, 0.02, np.nan]), vmax=0.02)
    assert c.shape == (4, 4) and c.dtype == np.uint8
    assert (c[:, 3] == 255).all()
    np.testing.assert_array_equal(c[3], c[0])                  # NaN counts as 0
    np.testing.assert_array_equal(thickness_colors([0.05], vmax=0.02), c[2:3])   # clipped at vmax
    assert thickness_colors(np.zeros(3)).shape == (3, 4)       # vmax 0 does not divide by zero


def test_shotcrete_ply_colours_grow_with_thickness(tmp_path):
    scene, _ = _wall_scene(with_floor=False)
    V, F = scene.vertices, scene.faces
    h = 0.1 * (V[:, 1] + 1.0) / 2.0          # 0 .. 10 cm along y
    V_after = V + h[:, None] * scene.vertex_normals_in
    p = tmp_path / "after.ply"
    write_shotcrete_ply(p, V_after, F, h)
    m = trimesh.load(p, process=False)
    np.testing.assert_array_equal(m.faces, F)
    np.testing.assert_allclose(m.vertices, V_after, atol=1e-5)
    rgb = np.asarray(m.visual.vertex_colors)[:, :3].astype(np.float64) / 255.0
    lum = rgb @ np.array([0.2126, 0.7152, 0.0722])
    order = np.argsort(h, kind="stable")
    assert np.all(np.diff(lum[order]) >= -0.01)                # monotone up to rounding
    assert lum[np.argmax(h)] - lum[np.argmin(h)] > 0.5
    np.testing.assert_array_equal(np.asarray(m.visual.vertex_colors), thickness_colors(h))
    t = read_ply_vertex_property(p, "thickness_m")
    np.testing.assert_allclose(t, h, atol=1e-7)
    with pytest.raises(KeyError):
        read_ply_vertex_property(p, "nope")


# ---------------------------------------------------------------------------------------------- JSON
def test_write_json_converts_numpy(tmp_path):
    p = tmp_path / "out.json"
    obj = {"a": np.float32(1.5), "b": np.arange(3), "c": (np.int64(2), np.bool_(True)),
           "d": {"e": np.array([[1.0, np.nan]])}, "f": float("inf")}
    write_json(p, obj)
    assert sorted(os.listdir(tmp_path)) == ["out.json"]
    text = p.read_text()
    assert text.startswith("{\n  ")
    back = json.loads(text)
    assert back == {"a": 1.5, "b": [0, 1, 2], "c": [2, True], "d": {"e": [[1.0, None]]}, "f": None}


# ---------------------------------------------------------------------------------------------- render
@pytest.mark.parametrize("size", [(640, 360), (333, 251)])
def test_render_heightmap_size_and_colours(tmp_path, size):
    scene, n_wall = _wall_scene(with_floor=True)
    c = scene.face_centroids
    hm = np.where(c[:, 1] < 0, 0.06, 0.0)
    hm[n_wall:] = 0.2                             # floor faces: thick, but must not be drawn
    p = tmp_path / "hm.png"
    info = render_heightmap_png(p, scene, hm, size_px=size, title="synthetic",
                                section_bounds={"3/3": (-1.0, 0.0), "2/3": (-0.83, -0.17),
                                                "1/3": (-0.67, -0.33)})
    img = _read_png(p)
    assert img.shape[:2] == (size[1], size[0])
    assert info["n_faces_drawn"] == n_wall
    assert info["r_mean_m"] == pytest.approx(np.mean(np.hypot(1.5, np.linspace(0.5, 2.0, 11))), rel=0.02)
    assert info["vmax_cm"] == pytest.approx(6.0)  # floor excluded from the colour scale too

    left, top, right, bottom = info["axes_px"]
    w, h = right - left, bottom - top
    rows = top + (np.array([0.3, 0.5, 0.7]) * h).astype(int)

    def px(fx, row):
        return img[row, left + int(fx * w), :3]

    grey = np.array(ZERO_COLOR[:3])
    for row in rows:
        for fx in (0.15, 0.4):                    # y < 0 (avoid the bound lines at -1, -0.83, -0.67, ...)
            hi = px(fx, row)
            assert np.ptp(hi) > 0.3, hi           # saturated colour, not grey
            assert np.abs(hi - grey).max() > 0.2
        for fx in (0.6, 0.75, 0.9):               # y > 0: zero thickness -> light grey
            np.testing.assert_allclose(px(fx, row), grey, atol=0.02)


def test_render_heightmap_rejects_wrong_length(tmp_path):
    scene, _ = _wall_scene(with_floor=False)
    with pytest.raises(ValueError):
        render_heightmap_png(tmp_path / "x.png", scene, np.zeros(scene.n_faces + 1))


def test_render_profile_size(tmp_path):
    arc = np.linspace(0, 12, 200)
    th = 0.05 + 0.01 * np.sin(arc)
    p = tmp_path / "profile.png"
    render_profile_png(p, arc, th, size_px=(900, 301), title="profile")
    assert _read_png(p).shape[:2] == (301, 900)
    p2 = tmp_path / "profile_default.png"
    render_profile_png(p2, arc, np.zeros_like(arc))
    assert _read_png(p2).shape[:2] == (500, 1200)
    assert sorted(os.listdir(tmp_path)) == ["profile.png", "profile_default.png"]


# ---------------------------------------------------------------------------------------------- atomic writes
def test_atomic_path_replaces_only_on_success(tmp_path):
    from shotsim.atomic import TMP_MARK, atomic_path, is_temp, write_text

    p = tmp_path / "f.txt"
    write_text(p, "old\n")
    with atomic_path(p) as tmp:
        assert os.path.dirname(tmp) == str(tmp_path) and is_temp(tmp) and tmp.endswith(".partial")
        assert p.read_text() == "old\n"                      # the target is untouched while writing
        with open(tmp, "w") as fh:
            fh.write("new\n")
    assert p.read_text() == "new\n" and os.listdir(tmp_path) == ["f.txt"]
    with pytest.raises(RuntimeError, match="half way"):
        with atomic_path(p) as tmp:
            with open(tmp, "w") as fh:
                fh.write("half")
            raise RuntimeError("half way")
    assert p.read_text() == "new\n" and os.listdir(tmp_path) == ["f.txt"]      # old file kept, no temporary
    names = set()
    for _ in range(3):                                         # every call gets its own temporary name
        with atomic_path(p, suffix=".npz") as tmp:
            names.add(os.path.basename(tmp))
    assert len(names) == 3 and all(n.startswith(TMP_MARK) and n.endswith("f.txt.npz") for n in names)


def test_atomic_writers_create_folders_and_leave_no_temporary(tmp_path):
    from results.export import write_npy
    from shotsim.atomic import write_bytes
    from shotsim.scene import load_scene, save_scene

    write_bytes(tmp_path / "a" / "b.bin", b"\x00\x01", makedirs=True, fsync=True)
    assert (tmp_path / "a" / "b.bin").read_bytes() == b"\x00\x01"
    with pytest.raises(FileNotFoundError):                      # no folder made unless asked
        write_bytes(tmp_path / "nope" / "c.bin", b"")
    h = np.arange(7, dtype=np.float32) / 3
    write_npy(tmp_path / "h" / "heightmap.npy", h)
    assert np.array_equal(np.load(tmp_path / "h" / "heightmap.npy"), h)
    scene, _ = _wall_scene()
    save_scene(scene, tmp_path / "s" / "scene.npz")             # np.savez needs the .npz temporary suffix
    assert np.array_equal(load_scene(tmp_path / "s" / "scene.npz").faces, scene.faces)
    assert os.listdir(tmp_path / "s") == ["scene.npz"] and os.listdir(tmp_path / "h") == ["heightmap.npy"]
