"""planner.mesh_io: reading, checking and orienting tunnel meshes (docs/design.md §8)."""
import math
import re
import struct

import numpy as np
import pytest
import trimesh

from planner.mesh_io import (MeshError, check_mesh, find_holes, inward_fraction, load_mesh, orient_inward,
                             save_mesh, section_centroid_xz)
from planner.tunnel import make_tunnel


@pytest.fixture(scope="module")
def coarse():
    return make_tunnel(length=2.0, face_area_cm2=40.0, seed=0)


def _raises(path, *words, **kw):
    with pytest.raises(MeshError) as e:
        load_mesh(path, **kw)
    msg = str(e.value)
    assert msg.startswith(path.name + ":") and "\n" not in msg, msg
    for w in words:
        assert w.lower() in msg.lower(), msg
    return msg


@pytest.mark.parametrize("ext", ["ply", "off", "obj"])
def test_round_trip_keeps_order(tmp_path, coarse, ext):
    p = tmp_path / f"t.{ext}"
    save_mesh(coarse, p)
    m = load_mesh(p)
    assert np.array_equal(m.faces, coarse.faces)
    assert np.allclose(m.vertices, coarse.vertices, atol=1e-6)
    assert m.metadata["notes"] == []


def test_stl_soup_is_merged(tmp_path, coarse):
    p = tmp_path / "t.stl"
    save_mesh(coarse, p)
    m = load_mesh(p)              # STL has no shared vertices: merged, else every edge would be a hole
    assert len(m.faces) == len(coarse.faces) and len(m.vertices) == len(coarse.vertices)
    assert np.allclose(m.triangles, coarse.triangles, atol=1e-5)   # face order kept


def test_missing_empty_and_faceless(tmp_path):
    _raises(tmp_path / "nope.ply", "cannot read")
    for name, text, needle in (
            ("e.ply", "", "empty"), ("e.off", "  \n", "empty"), ("z.off", "OFF\n0 0 0\n", "no faces"),
            ("pts.ply", "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                        "property float z\nend_header\n0 0 0\n1 1 1\n", "no faces"),
            ("x.dxf", "0\n", "unsupported"), ("bad.ply", "this is not a mesh\n", "cannot read")):
        (tmp_path / name).write_text(text)
        _raises(tmp_path / name, needle)


_CUBE_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
_CUBE_Q = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 4, 7, 3]])


def test_quads_are_refused(tmp_path):
    vtxt = "".join(f"{x} {y} {z}\n" for x, y, z in _CUBE_V)
    (tmp_path / "q.off").write_text("OFF\n# a cube\n8 6 0\n" + vtxt + "".join(f"4 {a} {b} {c} {d}\n"
                                                                             for a, b, c, d in _CUBE_Q))
    _raises(tmp_path / "q.off", "6 of 6 faces", "must be triangles")
    quads = "".join(f"f {a + 1} {b + 1} {c + 1} {d + 1}\n" for a, b, c, d in _CUBE_Q)
    (tmp_path / "q.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in _CUBE_V) + "f 1 2 3\n" + quads)
    _raises(tmp_path / "q.obj", "6 of 7 faces", "must be triangles")
    head = ("ply\nformat {} 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 7\nproperty list uchar int vertex_indices\nend_header\n")
    (tmp_path / "qa.ply").write_text(head.format("ascii") + vtxt + "3 0 1 2\n"
                                     + "".join(f"4 {a} {b} {c} {d}\n" for a, b, c, d in _CUBE_Q))
    _raises(tmp_path / "qa.ply", "must be triangles")
    body = _CUBE_V.astype("<f4").tobytes() + struct.pack("<B3i", 3, 0, 1, 2) + b"".join(
        struct.pack("<B4i", 4, *q) for q in _CUBE_Q)
    (tmp_path / "qb.ply").write_bytes(head.format("binary_little_endian").encode() + body)
    _raises(tmp_path / "qb.ply", "must be triangles")


def test_nan_vertices(tmp_path, coarse):
    m = coarse.copy()
    m.vertices[5] = [np.nan, 0.0, 1.0]
    save_mesh(m, tmp_path / "n.ply")
    _raises(tmp_path / "n.ply", "NaN")
    (tmp_path / "n.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 inf\n0 1 0\n3 0 1 2\n")
    _raises(tmp_path / "n.off", "NaN or infinite")


def test_millimetres(tmp_path, coarse):
    mm = trimesh.Trimesh(coarse.vertices * 1000.0, coarse.faces, process=False)
    save_mesh(mm, tmp_path / "mm.ply")
    _raises(tmp_path / "mm.ply", "millimetres", "use --units mm")
    m = load_mesh(tmp_path / "mm.ply", units="mm")
    assert np.allclose(m.vertices, coarse.vertices, atol=1e-6)
    tiny = trimesh.Trimesh(coarse.vertices * 1e-3, coarse.faces, process=False)
    save_mesh(tiny, tmp_path / "tiny.ply")
    _raises(tmp_path / "tiny.ply", "wrong units")


def _punch(mesh, point, radius):
    """Remove the faces whose centroid is within radius (m) of point (3,)."""
    keep = np.linalg.norm(mesh.triangles_center - point, axis=1) > radius
    return trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False), int((~keep).sum())


def _near(msg):
    y, z = re.search(r"near y = (\S+) m, z = (\S+) m", msg).groups()
    return float(y), float(z)


def test_hole_is_reported_tube_ends_are_not(tmp_path, coarse):
    check_mesh(coarse)                                     # the two open ends are fine
    crown = coarse.vertices[np.argmin(np.abs(coarse.vertices[:, 0]) + np.abs(coarse.vertices[:, 1] - 0.3))]
    holed, n_removed = _punch(coarse, crown, radius=0.15)
    assert n_removed >= 3
    save_mesh(holed, tmp_path / "h.ply")
    msg = _raises(tmp_path / "h.ply", "1 hole ", "tube ends")
    y, z = _near(msg)
    assert abs(y - 0.3) < 0.05 and abs(z - crown[2]) < 0.05
    side = coarse.vertices[np.argmin(np.abs(coarse.vertices[:, 2] - 2.5) + np.abs(coarse.vertices[:, 1] + 0.5)
                                     + 10 * (coarse.vertices[:, 0] < 0))]
    two, _ = _punch(holed, side, radius=0.3)
    h = find_holes(two)
    assert len(h) == 2 and np.linalg.norm(h[0]["center"] - side) < 0.1   # the largest first
    save_mesh(two, tmp_path / "h2.ply")
    y, z = _near(_raises(tmp_path / "h2.ply", "2 holes"))
    assert abs(y + 0.5) < 0.05 and abs(z - 2.5) < 0.05
    check_mesh(holed, holes=False)


def test_hole_touching_an_end_is_a_hole(coarse):
    c = coarse.triangles_center
    keep = ~((c[:, 1] > 0.9) & (np.abs(c[:, 0]) < 0.2) & (c[:, 2] > 5))
    m = trimesh.Trimesh(coarse.vertices, coarse.faces[keep], process=False)
    with pytest.raises(MeshError, match="1 hole"):
        check_mesh(m, "cut")


def test_floorless_tunnel_is_open_at_the_bottom_not_holed(coarse):
    nw = coarse.metadata["n_wall_faces"]
    arch = trimesh.Trimesh(coarse.vertices, coarse.faces[:nw], process=False)
    check_mesh(arch, "arch")
    crown = arch.vertices[np.argmax(arch.vertices[:, 2])]
    holed, _ = _punch(arch, crown, radius=0.2)
    with pytest.raises(MeshError, match="1 hole"):
        check_mesh(holed, "arch")


def test_inverted_normals_are_fixed(tmp_path, coarse, caplog):
    inv = coarse.copy()
    inv.invert()
    save_mesh(inv, tmp_path / "inv.ply")
    m = load_mesh(tmp_path / "inv.ply")
    assert np.array_equal(m.faces, coarse.faces)           # same faces, same order, winding back inward
    assert any("flipped" in n for n in m.metadata["notes"])
    assert "inv.ply" in caplog.text and "flipped" in caplog.text
    again = orient_inward(m)
    assert again is m and inward_fraction(m, section_centroid_xz(m)) == 1.0


def test_inconsistent_winding_is_repaired(coarse):
    f = coarse.faces.copy()
    flip = coarse.triangles_center[:, 0] > 0.5
    f[flip] = f[flip][:, ::-1]
    m = trimesh.Trimesh(coarse.vertices, f, process=False)
    frac = inward_fraction(m, (0.0, 3.1))
    assert 0.3 < frac < 0.75
    out = orient_inward(m, (0.0, 3.1), name="mix")
    assert inward_fraction(out, (0.0, 3.1)) == 1.0
    assert "inconsistent" in out.metadata["notes"][0] and inward_fraction(m, (0.0, 3.1)) == frac


def test_section_centroid_of_circle_segment():
    m = make_tunnel(length=2.0, face_area_cm2=40.0, relief_on=False)
    r, d = 4.35, 2.55                                     # circle minus the cap below the chord z = 0
    a = math.acos(d / r)
    cap_area = r * r * (a - math.sin(a) * math.cos(a))
    cap_z = d - 4 * r * math.sin(a) ** 3 / (3 * (2 * a - math.sin(2 * a)))
    z = (math.pi * r * r * d - cap_area * cap_z) / (math.pi * r * r - cap_area)
    c = section_centroid_xz(m)
    assert abs(c[0]) < 1e-6 and abs(c[1] - z) < 2e-3
