"""The interactive 3-D view (results.view, `shotsim view`): result directories of each kind (crafted with
known arrays, no simulation), cropping and decimation invariants, a self-contained page, and a real browser:
headless Chromium with software WebGL draws the canvas, whose pixels (read back through Plotly.toImage)
show the colour-mapped layer and the red section bounds."""
from __future__ import annotations

import base64
import html
import io
import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from cli_util import assert_one_error_line, call
from results import view
from results.export import write_json, write_mesh_ply, write_steps_parquet
from shotsim import Trajectory
from shotsim.metrics import part_bounds

AXIS_XZ = (0.0, 2.55)             # the czech-single-160 profile's centre


def _blob(cen, y_mid=0.0):
    """A Gaussian layer on the crown: 6 cm peak at angle 90 deg, y = y_mid; (nf,) m."""
    th = np.arctan2(cen[:, 2] - AXIS_XZ[1], cen[:, 0] - AXIS_XZ[0])
    return 0.06 * np.exp(-((th - np.pi / 2) * 4.35) ** 2 / (2 * 0.6 ** 2) - (cen[:, 1] - y_mid) ** 2 / (2 * 0.3 ** 2))


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    """A simulate directory with sections/ and executed/ beside it, on a 2 m, 40 cm² tunnel."""
    from planner.tunnel import make_tunnel

    d = tmp_path_factory.mktemp("view") / "run"
    mesh = make_tunnel(length=2.0, face_area_cm2=40.0, seed=3)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    cen = v[f].mean(axis=1)
    h = _blob(cen).astype(np.float32).astype(np.float64)           # as heightmap.npy stores it
    write_mesh_ply(d / "mesh.ply", v, f)
    np.save(d / "heightmap.npy", h.astype(np.float32))
    t = np.linspace(0, 2 * np.pi * 3, 300)
    th = np.pi / 2 + 0.35 * np.cos(t) / 4.35
    tcp = np.stack([4.35 * np.cos(th), 0.35 * np.sin(t), AXIS_XZ[1] + 4.35 * np.sin(th)], axis=1)
    axis = np.stack([np.cos(th), np.zeros_like(th), np.sin(th)], axis=1)        # nozzle -> wall: outwards
    write_steps_parquet(d / "steps.parquet", t, tcp, axis, tcp - 1.2 * axis, np.full(len(t), 1e-4))
    bounds = {k: list(b) for k, b in part_bounds(-0.6, 0.6).items()}
    write_json(d / "metrics.json", {"params": Trajectory().to_dict(), "steps": len(t), "sections": {},
                                    "section_bounds_m": bounds})
    os.makedirs(d / "sections")
    np.save(d / "sections" / "heightmap.npy", (h + _blob(cen, -0.5)).astype(np.float32))
    write_json(d / "sections" / "metrics.json", {
        "params": Trajectory().to_dict(), "sections": 2, "increment": 0.5, "on_post_mesh": False,
        "combined": {"section_y_lo_m": -1.0, "section_y_hi_m": 0.5}, "after_each_section": []})
    os.makedirs(d / "executed")
    np.save(d / "executed" / "heightmap.npy", (0.9 * h).astype(np.float32))
    log = d / "executed.csv"
    rows = [[f"{ti:.3f}", str(i), *["0"] * 6, *map(str, p), *map(str, a), "1" if i % 10 else "0"]
            for i, (ti, p, a) in enumerate(zip(t, tcp, axis))]
    from robot_link.emulator import LOG_COLUMNS
    log.write_text(",".join(LOG_COLUMNS) + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    write_json(d / "executed" / "metrics.json", {"log": str(log), "params": Trajectory().to_dict(), "executed": {}})
    return {"dir": d, "h": h, "nf": len(f), "tcp": tcp}


def test_load_result_reads_each_kind(result):
    d = result["dir"]
    sim = view.load_result(d)
    assert sim["kind"] == "simulate" and sim["faces"].shape == (result["nf"], 3)
    np.testing.assert_allclose(sim["thickness_m"], result["h"], rtol=1e-6)
    np.testing.assert_allclose(sim["tcp"], result["tcp"])
    assert sim["section_bounds_m"]["3/3"] == [-0.6, 0.6]
    sec = view.load_result(d / "sections")
    assert sec["kind"] == "sections" and sec["section_bounds_m"]["3/3"] == pytest.approx([-1.0, 0.5])
    assert sec["thickness_m"].max() > sim["thickness_m"].max() and "2 sections" in sec["title"]
    ex = view.load_result(d / "executed")
    assert ex["kind"] == "executed" and ex["section_bounds_m"] == sim["section_bounds_m"]
    assert len(ex["tcp"]) == 300 - 30                              # spraying rows of the log only
    np.testing.assert_allclose(ex["thickness_m"], 0.9 * sim["thickness_m"], rtol=1e-6, atol=1e-9)


def test_crop_keeps_the_sprayed_box_plus_margin(result):
    data = view.load_result(result["dir"])
    v, f, h = data["vertices"], data["faces"], data["thickness_m"]
    vc, fc, hc, kept = view.crop(v, f, h, margin_m=0.2)
    cen = v[f].mean(axis=1)
    wet = h > view.SPRAYED_M
    lo, hi = cen[wet].min(axis=0) - 0.2, cen[wet].max(axis=0) + 0.2
    inside = np.all((cen >= lo) & (cen <= hi), axis=1)
    assert np.array_equal(kept, np.flatnonzero(inside)) and wet[~inside].sum() == 0
    assert 0 < len(fc) < len(f) and np.array_equal(hc, h[kept])
    np.testing.assert_array_equal(vc[fc], v[f[kept]])                # same triangles, re-indexed


def test_decimation_keeps_area_and_the_mean_layer():
    from planner.scene_build import flat_wall

    m = flat_wall(width=3.0, height=3.0, face_area_cm2=4.0)           # 22,500 faces, 9 m²
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    cen = v[f].mean(axis=1)
    vals = 5.0 + np.sin(3 * cen[:, 1]) * np.cos(2 * cen[:, 2])
    vd, fd, hd = view.decimate(v, f, vals, 4000)
    assert 2500 <= len(fd) <= 4000
    area = lambda vv, ff: 0.5 * np.linalg.norm(np.cross(vv[ff][:, 1] - vv[ff][:, 0], vv[ff][:, 2] - vv[ff][:, 0]), axis=1)
    a0, a1 = area(v, f), area(vd, fd)
    assert a1.sum() == pytest.approx(a0.sum(), rel=0.03)
    assert (a1 * hd).sum() / a1.sum() == pytest.approx((a0 * vals).sum() / a0.sum(), rel=0.01)
    assert hd.min() >= vals.min() - 1e-12 and hd.max() <= vals.max() + 1e-12   # means of merged faces
    n0 = np.cross(v[f][:, 1] - v[f][:, 0], v[f][:, 2] - v[f][:, 0])[0]
    n1 = np.cross(vd[fd][:, 1] - vd[fd][:, 0], vd[fd][:, 2] - vd[fd][:, 0])
    assert np.all(n1 @ n0 > 0)                                        # winding kept
    assert view.decimate(v, f, vals, len(f))[1] is f                  # below the limit: unchanged


def test_page_is_self_contained_and_bounded(result, tmp_path):
    info = view.write_view(result["dir"], tmp_path / "v.html", max_faces=1000)
    text = (tmp_path / "v.html").read_text()
    assert info["faces_total"] == result["nf"] and info["faces_drawn"] <= 1000 < info["faces_cropped"] < info["faces_total"]
    assert info["path_points"] == 300 and info["vmax_cm"] == pytest.approx(6.0, rel=0.1)
    assert re.search(r"<script[^>]*\ssrc=", text) is None and "<link" not in text and "<iframe" not in text
    assert "plotly.js v" in text or "plotly.js" in text              # the library inline
    assert len(text) < 12e6
    frag = view.view_fragment(view.load_result(result["dir"]), include_plotlyjs=False, div_id="v3d")
    assert 'id="v3d"' in frag and "Plotly.newPlot" in frag and len(frag) < 2e6 < len(text)


def test_view_cli(result, tmp_path):
    rc, out, err = call(["view", result["dir"] / "sections", "--out", tmp_path / "s.html"])
    assert rc == 0, err
    assert "sections:" in out and (tmp_path / "s.html").stat().st_size > 1e6
    rc, out, err = call(["view", result["dir"] / "executed"])
    assert rc == 0 and (result["dir"] / "executed" / "view.html").exists()
    for argv, needle in ((["view", tmp_path], "not a result directory"),
                         (["view", tmp_path / "none"], "no such result directory"),
                         (["view", result["dir"], "--max-faces", "3"], "--max-faces"),
                         (["view", result["dir"], "--out", tmp_path], "is a directory")):
        rc, _, err = call(argv)
        assert_one_error_line(rc, err, needle)


CHECK = """<script>
window.__errors = [];
window.addEventListener('error', e => window.__errors.push(String(e.message)), true);
function __report(s) { const d = document.createElement('pre'); d.id = 'check'; d.textContent = JSON.stringify(s);
                       document.body.appendChild(d); }
window.addEventListener('load', () => setTimeout(() => {
  const gd = document.getElementById('shotsim-3d');
  if (!gd || !gd._fullLayout) { __report({errors: window.__errors.concat(['no plot'])}); return; }
  const cv = Array.from(gd.querySelectorAll('canvas')).map(c => [c.width, c.height,
      !!(c.getContext('webgl2') || c.getContext('webgl') || c.getContext('experimental-webgl'))]);
  Plotly.toImage(gd, {format: 'png', width: 800, height: 600})
    .then(url => __report({canvases: cv, errors: window.__errors, png: url,
                           fetched: performance.getEntriesByType('resource').map(e => e.name)}))
    .catch(e => __report({canvases: cv, errors: window.__errors.concat([String(e)])}));
}, 300));
</script>"""


def _chromium():
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if not path:
        pytest.skip("chromium is not installed (Debian: apt-get install -y chromium; .ci/run installs it when "
                    "it runs as root with apt-get)")
    return path


def check_view_page(page_html: str, tmp_path, *, timeout: float = 120):
    """Load page_html (a page holding plotly views) with CHECK appended in headless Chromium (software GL, every
    host unresolvable), assert no JS error, drawn WebGL canvases and nothing fetched; returns the rendered
    plot as PNG bytes."""
    exe = _chromium()
    page = tmp_path / "check.html"
    page.write_text(page_html.replace("</body>", CHECK + "</body>", 1))
    cmd = [exe, "--headless", "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
           "--enable-unsafe-swiftshader", "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
           "--window-size=1000,700", "--virtual-time-budget=3000", "--host-resolver-rules=MAP * ~NOTFOUND",
           "--dump-dom", page.as_uri()]
    dom = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout).stdout
    m = re.search(r'<pre id="check">(.*?)</pre>', dom, re.S)
    assert m, f"the check script did not report (chromium output {len(dom)} chars)"
    rep = json.loads(html.unescape(m.group(1)))
    assert rep["errors"] == [] and rep["canvases"] and all(c[2] and c[0] > 100 for c in rep["canvases"])
    assert [u for u in rep["fetched"] if not u.startswith(("data:", "blob:"))] == []     # no network, no file
    return base64.b64decode(rep["png"].split(",", 1)[1])


def test_view_renders_non_blank_in_headless_chromium(result, tmp_path):
    from PIL import Image

    view.write_view(result["dir"], tmp_path / "v.html", max_faces=5000)      # small: quick in software GL
    png = check_view_page((tmp_path / "v.html").read_text(), tmp_path)
    (tmp_path / "render.png").write_bytes(png)
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    assert img.shape == (600, 800, 3)
    plot = img[60:, :640].reshape(-1, 3).astype(float)    # the 3-D scene: below the title, left of the colour bar
    assert plot.std() > 30 and len(np.unique(plot, axis=0)) > 500
    level, lit = _viridis_level(plot)
    assert (lit & (level <= 0.2)).sum() > 5000                      # the thin edge of the layer, dark purple
    assert (lit & (level >= 0.7)).sum() > 500                       # its thick middle, green to yellow
    r, g, b = plot.T
    assert ((r > 170) & (g < 90) & (b < 90)).sum() > 100            # the red section bounds


def _viridis_level(rgb):
    """Level 0..1 on the viridis scale of each pixel (n, 3), whatever its shading (the nearest colour of the
    scale up to a brightness factor 0.3..1.3), and whether the pixel is such a shaded scale colour at all."""
    from matplotlib import colormaps

    lut = colormaps["viridis"](np.linspace(0, 1, 64))[:, :3] * 255
    dot, l2, p2 = rgb @ lut.T, (lut ** 2).sum(axis=1), (rgb ** 2).sum(axis=1)
    res2 = p2[:, None] - dot ** 2 / l2                            # |p - s l|² at the best brightness s
    k = res2.argmin(axis=1)
    scale = dot[np.arange(len(rgb)), k] / l2[k]
    lit = (np.sqrt(np.maximum(res2[np.arange(len(rgb)), k], 0)) < 0.06 * np.sqrt(p2) + 2) & (scale > 0.3) & (scale < 1.3)
    return k / 63, lit
