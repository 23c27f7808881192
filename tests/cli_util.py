"""Helpers shared by the CLI tests: in-process calls, the one-line error contract, a private scene cache
and a coarse tunnel mesh per test module."""
from __future__ import annotations

import contextlib
import io

import pytest

from shotsim_cli.main import main


def call(argv):
    """main(argv) in-process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def use_cache(mp, path) -> None:
    """SHOTSIM_CACHE=path under the MonkeyPatch mp: the variable (child processes, in-process `main()` calls) and
    the library's setting (shotsim.compile_cache.project_cache_dir), both undone by mp."""
    from shotsim import compile_cache

    mp.setenv("SHOTSIM_CACHE", str(path))
    mp.setattr(compile_cache, "_state", dict(compile_cache._state, cache_dir=str(path)))


def assert_one_error_line(rc, err, *needles):
    """Bad input: exit 2, exactly one `shotsim: error:` line on stderr, no traceback."""
    assert rc == 2, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("shotsim: error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], err


@pytest.fixture(scope="module", autouse=True)
def cache(tmp_path_factory):
    """A scene cache private to the module (SHOTSIM_CACHE)."""
    d = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        use_cache(mp, d)
        yield d


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("cli")


@pytest.fixture(scope="module")
def coarse_mesh(work):
    """A 2 m tunnel with 40 cm² faces written by `shotsim tunnel`: (path, stdout)."""
    path = work / "coarse.ply"
    rc, out, err = call(["tunnel", "--out", path, "--length", 2, "--face-area-cm2", 40])
    assert rc == 0, err
    return path, out


def write_measured_dir(d, scene, thickness, sigma):
    """A measured-layer directory as `shotsim measure` writes it, with the columns calibrate and touchup read
    (thickness.parquet, every face measured) and the mesh (mesh.ply, the scene's faces in order). Returns d."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq
    import trimesh

    d.mkdir(parents=True, exist_ok=True)
    c = scene.face_centroids
    nf = scene.n_faces
    pq.write_table(pa.table({"face": np.arange(nf, dtype=np.int32), "centroid_x_m": c[:, 0], "centroid_y_m": c[:, 1],
                             "centroid_z_m": c[:, 2], "area_m2": scene.face_areas, "thickness_m": thickness,
                             "sigma_m": sigma, "n_points": np.full(nf, 20, np.int32),
                             "flag": ["measured"] * nf}), d / "thickness.parquet")
    trimesh.Trimesh(scene.vertices, scene.faces, process=False).export(d / "mesh.ply")
    return d


@contextlib.contextmanager
def optimisers_made(cls):
    """The optimisers that cls.make_optimiser (a sweep config class) builds inside the block: a list filled as
    they are made, for the no-recompile checks that reuse a sweep's own optimiser."""
    made, make = [], cls.make_optimiser

    def spy(self, sim):
        made.append(make(self, sim))
        return made[-1]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cls, "make_optimiser", spy)
        yield made
