"""planner.tunnel: the synthetic tunnel profiles (docs/design.md §10)."""
import math

import numpy as np
import pytest

from planner import tunnel
from planner.mesh_io import boundary_loops, find_holes, inward_fraction
from planner.tunnel import RELIEF_MAX, make_tunnel

R, ZC = 4.35, 2.55


@pytest.fixture(scope="module")
def default_tunnel():
    return make_tunnel()


def _wall_floor(mesh):
    nw = mesh.metadata["n_wall_faces"]
    return np.arange(nw), np.arange(nw, len(mesh.faces))


def test_default_size_and_face_area(default_tunnel):
    m = default_tunnel
    wall, floor = _wall_floor(m)
    assert 160_000 <= len(wall) <= 180_000
    area_cm2 = m.area_faces[wall] * 1e4
    assert abs(area_cm2.mean() - 9.0) < 1.5
    assert m.vertices[:, 1].min() == -4.0 and m.vertices[:, 1].max() == 4.0


def test_default_closed_except_two_tube_ends(default_tunnel):
    m = default_tunnel
    loops = boundary_loops(m)
    assert len(loops) == 2
    ends = sorted(float(m.vertices[e.ravel(), 1].mean()) for e in loops)
    assert ends == [-4.0, 4.0]
    for e in loops:
        assert np.ptp(m.vertices[e.ravel(), 1]) == 0.0
    assert find_holes(m) == []
    # every interior edge is shared by exactly two faces (manifold)
    _, counts = np.unique(m.edges_sorted, axis=0, return_counts=True)
    assert set(np.unique(counts)) == {1, 2}


def test_default_floor_and_winding(default_tunnel):
    m = default_tunnel
    wall, floor = _wall_floor(m)
    assert m.vertices[:, 2].min() == 0.0
    assert np.all(m.triangles[floor][:, :, 2] == 0.0)
    assert np.all(m.face_normals[floor][:, 2] > 0.999)              # floor faces up
    half = math.sqrt(R**2 - ZC**2)
    fx = m.triangles[floor][:, :, 0]
    assert np.isclose(fx.max(), half) and np.isclose(fx.min(), -half)
    assert inward_fraction(m, (0.0, ZC)) == 1.0                      # wall faces the axis
    c = m.triangles_center[wall][:, [0, 2]] - [0.0, ZC]
    assert np.all(np.einsum("ij,ij->i", m.face_normals[wall][:, [0, 2]], c) < 0)


def test_default_profile_radius_and_relief(default_tunnel):
    m = default_tunnel
    n_s, n_y = m.metadata["wall_grid"]
    wall_v = m.vertices[: n_s * n_y]
    rr = np.hypot(wall_v[:, 0], wall_v[:, 2] - ZC)
    assert rr.min() >= R - 1e-9
    assert rr.max() <= R + RELIEF_MAX + 1e-9
    relief = rr - R
    assert 0.005 < relief.mean() < 0.04                              # a few cm of smooth overbreak
    assert relief.max() > 0.07                                       # and ~10 cm pockets
    crown = wall_v[np.abs(wall_v[:, 0]) < 0.05]
    assert np.all(np.abs(crown[:, 2] - (ZC + R)) <= RELIEF_MAX + 1e-9)
    corner = wall_v.reshape(n_s, n_y, 3)[[0, -1]]                    # floor corners: no relief
    assert np.all(corner[..., 2] == 0.0)


def test_seeded_determinism():
    a = make_tunnel(length=2.0, face_area_cm2=40.0, seed=3)
    b = make_tunnel(length=2.0, face_area_cm2=40.0, seed=3)
    c = make_tunnel(length=2.0, face_area_cm2=40.0, seed=4)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert np.array_equal(a.faces, c.faces)
    assert np.abs(a.vertices - c.vertices).max() > 0.01


def test_relief_free_profile_is_exact():
    m = make_tunnel(length=2.0, face_area_cm2=40.0, relief_on=False)
    wall, _ = _wall_floor(m)
    v = m.vertices[np.unique(m.faces[wall])]
    assert np.allclose(np.hypot(v[:, 0], v[:, 2] - ZC), R, atol=1e-12)
    assert abs(m.area_faces[wall].mean() * 1e4 - 40.0) < 4.0


def test_horseshoe_closed_star_shaped_inward():
    m = make_tunnel("horseshoe", length=2.0, face_area_cm2=40.0, seed=1)
    assert find_holes(m) == [] and len(boundary_loops(m)) == 2
    n_s, n_y = m.metadata["wall_grid"]
    grid = m.vertices[: n_s * n_y].reshape(n_s, n_y, 3)
    ang = np.unwrap(np.arctan2(grid[..., 2] - 2.3, grid[..., 0]), axis=0)
    assert np.all(np.diff(ang, axis=0) > 0)                           # star-shaped from (0, 2.3)
    floor_x = grid[[0, -1], 0, 0]
    assert 6.5 < floor_x[0] - floor_x[1] < 7.5
    assert inward_fraction(m, (0.0, 2.3)) == 1.0
    assert 6.4 < m.vertices[:, 2].max() < 6.6 + RELIEF_MAX


@pytest.mark.parametrize("kw", [
    {"profile": "oval"}, {"length": 0.0}, {"length": -1.0}, {"length": float("nan")},
    {"face_area_cm2": 0.0}, {"face_area_cm2": -9.0}, {"face_area_cm2": 1e9}, {"face_area_cm2": 1e-6},
    {"length": 1e5, "face_area_cm2": 1.0},
])
def test_bad_arguments(kw):
    with pytest.raises(ValueError):
        make_tunnel(**kw)


def test_profile_length():
    a0 = math.asin(-ZC / R)
    assert math.isclose(tunnel.profile_length(), R * (math.pi - 2 * a0))
