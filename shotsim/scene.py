"""The scene: mesh arrays plus the surface chart, as plain numpy (host side).

A scene file (`.npz`) is everything an accelerator node needs to run the kernels: it is written by
`planner.scene_build` (trimesh ray casting) and read here with numpy only.

Conventions (docs/design.md §3, §5):
- World frame: y along the tunnel, z up, x across; metres.
- Chart: the wall is star-shaped from a straight axis parallel to y through (x_a, z_a) = `axis_xz`.
  A wall point is P(theta, y) = (x_a + r cos(theta), y, z_a + r sin(theta)) with
  theta = atan2(z - z_a, x - x_a) unwrapped into [THETA_SEAM, THETA_SEAM + 2 pi) (seam straight down, under
  the floor, where no path goes). `chart_r[k, j]` is r at theta_k = chart_theta0 + k*chart_dtheta,
  y_j = chart_y0 + j*chart_dy; NaN where the ray found no wall.
- `chart_normal_in[k, j]` is the unit wall normal there (mean of mesh vertex normals within
  `normal_radius`), pointing INTO the tunnel (towards the nozzle). The spray attack axis is its negative.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import os

import numpy as np

from shotsim.atomic import atomic_path
from shotsim.errors import InputError

THETA_SEAM = -np.pi / 2
SCENE_FORMAT = 1

_ARRAY_FIELDS = (
    "vertices", "faces", "vertex_normals_in", "chart_r", "chart_normal_in", "axis_xz",
)
_SCALAR_FIELDS = (
    "chart_theta0", "chart_dtheta", "chart_y0", "chart_dy", "ground_z", "normal_radius",
)


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """Mesh + surface chart.

    vertices: (nv, 3) float64, m. faces: (nf, 3) int64 vertex indices (mesh face order is kept everywhere:
    heightmaps are indexed like `faces`). vertex_normals_in: (nv, 3) float64 unit, into the tunnel.
    chart_r: (n_theta, n_y) float32, m. chart_normal_in: (n_theta, n_y, 3) float32 unit.
    axis_xz: (2,) float64, m. chart_theta0, chart_dtheta: rad. chart_y0, chart_dy: m.
    ground_z: floor top level (m); faces at or below it are not part of a section.
    normal_radius: sampling radius of chart_normal_in (m). mesh_sha256: hash of vertices+faces.
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_normals_in: np.ndarray
    chart_r: np.ndarray
    chart_normal_in: np.ndarray
    axis_xz: np.ndarray
    chart_theta0: float
    chart_dtheta: float
    chart_y0: float
    chart_dy: float
    ground_z: float = 0.0
    normal_radius: float = 0.1
    name: str = "mesh"

    @functools.cached_property
    def derived(self) -> dict:
        """Values computed from this scene once and kept with it ({name: value}; device.relief_m's per radius):
        gone with the scene, never saved."""
        return {}

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def triangles(self) -> np.ndarray:
        """(nf, 3, 3) float64 face vertex positions, m."""
        return self.vertices[self.faces]

    @property
    def face_centroids(self) -> np.ndarray:
        return self.triangles.mean(axis=1)

    @property
    def face_areas(self) -> np.ndarray:
        tri = self.triangles
        return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)

    @property
    def face_normals_in(self) -> np.ndarray:
        """(nf, 3) unit face normals pointing into the tunnel (same winding as the mesh; the scene builder
        orients the mesh so that the right-hand normal points inwards)."""
        tri = self.triangles
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)

    @property
    def chart_shape(self) -> tuple[int, int]:
        return tuple(self.chart_r.shape)

    @property
    def y_range(self) -> tuple[float, float]:
        return float(self.vertices[:, 1].min()), float(self.vertices[:, 1].max())

    @property
    def mesh_sha256(self) -> str:
        return mesh_hash(self.vertices, self.faces)

    def chart_point(self, theta, y, r):
        """World points of chart coordinates: theta (...,) rad, y (...,) m, r (...,) m -> (..., 3)."""
        theta, y, r = np.broadcast_arrays(theta, y, r)
        xa, za = self.axis_xz
        return np.stack([xa + r * np.cos(theta), y, za + r * np.sin(theta)], axis=-1)

    def to_chart(self, points):
        """(..., 3) world points -> (theta, y, r), theta unwrapped into [THETA_SEAM, THETA_SEAM + 2 pi)."""
        points = np.asarray(points, dtype=np.float64)
        dx = points[..., 0] - self.axis_xz[0]
        dz = points[..., 2] - self.axis_xz[1]
        theta = np.mod(np.arctan2(dz, dx) - THETA_SEAM, 2 * np.pi) + THETA_SEAM
        return theta, points[..., 1], np.hypot(dx, dz)


def mesh_hash(vertices: np.ndarray, faces: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    return h.hexdigest()


def save_scene(scene: Scene, path: str | os.PathLike) -> None:
    """Write a scene as one `.npz`, atomically (shotsim.atomic: concurrent writers of the same cache file never
    see a partial file). Creates the parent folder."""
    arrays = {k: np.asarray(getattr(scene, k)) for k in _ARRAY_FIELDS}
    arrays.update({k: np.float64(getattr(scene, k)) for k in _SCALAR_FIELDS})
    arrays["name"] = np.array(scene.name)
    arrays["format"] = np.int64(SCENE_FORMAT)
    with atomic_path(path, suffix=".npz", makedirs=True) as tmp:      # np.savez adds .npz to other names
        np.savez_compressed(tmp, **arrays)


class SceneError(InputError):
    """A scene file that cannot be used."""


def load_scene(path: str | os.PathLike) -> Scene:
    try:
        with np.load(os.fspath(path), allow_pickle=False) as z:
            if int(z.get("format", -1)) != SCENE_FORMAT:
                raise SceneError(f"{path}: not a shotsim scene file (format {SCENE_FORMAT})")
            kw = {k: z[k] for k in _ARRAY_FIELDS}
            kw.update({k: float(z[k]) for k in _SCALAR_FIELDS})
            kw["name"] = str(z["name"])
    except (OSError, KeyError, ValueError) as e:
        if isinstance(e, SceneError):
            raise
        raise SceneError(f"{path}: cannot read scene file ({e})") from None
    kw["vertices"] = kw["vertices"].astype(np.float64)
    kw["faces"] = kw["faces"].astype(np.int64)
    return Scene(**kw)
