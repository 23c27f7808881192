"""Every file in examples/ runs for real: the grid TOML through `shotsim sweep grid`, the params JSON through
`shotsim simulate` and `shotsim plan`, the cell JSON through `shotsim plan`, and api.py as a script on the
sweep's dataset. All on a 2 m tunnel with 40 cm² faces. The same set (examples/params.json) is computed three
ways (sweep row, simulate, api.py) and must give the same metrics."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from cli_util import cache, call, coarse_mesh, work  # noqa: F401  (module fixtures)

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples"


def test_examples_folder_holds_what_the_tests_run():
    assert {p.name for p in EX.iterdir() if not p.name.startswith(".")} >= {
        "grid.toml", "params.json", "cell.json", "api.py"}


@pytest.fixture(scope="module")
def sweep(coarse_mesh, work):  # noqa: F811
    out = work / "sweep"
    rc, stdout, err = call(["sweep", "grid", "--grid", EX / "grid.toml", "--mesh", coarse_mesh[0],
                            "--out", out, "-q"])
    assert rc == 0, err
    from results import load_pandas
    return out, load_pandas([str(out)])


@pytest.fixture(scope="module")
def simulated(coarse_mesh, work):  # noqa: F811
    out = work / "sim"
    rc, stdout, err = call(["simulate", "--params", EX / "params.json", "--mesh", coarse_mesh[0],
                            "--out", out, "--json"])
    assert rc == 0, err
    return json.loads(stdout)


def test_grid_toml_sweeps_every_set(sweep):
    out, df = sweep
    grid = tomllib.loads((EX / "grid.toml").read_text())
    assert len(df) == 4 and df["run_id"].is_unique
    assert sorted(zip(df["speed"].round(6), df["radius"].round(6))) == [
        (0.3, 0.2), (0.3, 0.3), (0.4, 0.2), (0.4, 0.3)]
    assert (df["path"] == grid["path"]).all() and (df["frequency"] == grid["fixed"]["frequency"]).all()
    assert ((df["coverage"] > 0) & (df["coverage"] <= 1) & (df["mean_cm"] > 0)).all()


def test_params_json_simulates_the_same_set_as_the_sweep_row(sweep, simulated):
    params = json.loads((EX / "params.json").read_text())
    assert {k: simulated["params"][k] for k in params} == params
    _, df = sweep
    row = df[(df["speed"].round(6) == params["speed"]) & (df["radius"].round(6) == params["radius"])].iloc[0]
    whole = simulated["sections"]["3/3"]
    for name in ("mean_cm", "std_cm", "nstd", "max_cm", "coverage"):
        assert whole[name] == pytest.approx(float(row[name]), rel=1e-5, abs=1e-7), name
    assert simulated["steps"] == int(row["steps"])


def test_cell_json_is_the_plans_cell(coarse_mesh, work):  # noqa: F811
    cell = json.loads((EX / "cell.json").read_text())
    from planner.cell import load_cell
    assert load_cell(str(EX / "cell.json")).to_dict() == cell      # every key, nothing unknown
    out = work / "plan"
    rc, stdout, err = call(["plan", "--params", EX / "params.json", "--cell", EX / "cell.json",
                            "--mesh", coarse_mesh[0], "--breaks", 100, "--out", out, "--json"])
    assert rc == 0, err
    plan = json.loads((out / "plan.json").read_text())
    summary = json.loads(stdout)                                      # --json: stdout is one JSON object
    assert summary["targets"] == len(plan["targets"]) and summary["unreachable"] == 0
    assert summary["params"] == plan["params"] and summary["car_y"] == cell["car_y"]
    assert plan["cell"] == cell and plan["robot"] == cell["robot"]
    assert plan["sections"][0]["car_y"] == cell["car_y"]             # the file's car position was used
    assert len(plan["targets"]) > 100 and plan["unreachable"] == []


def test_api_script_prints_the_simulated_metrics_and_reads_the_dataset(sweep, simulated, cache):  # noqa: F811
    out, df = sweep
    env = dict(os.environ, SHOTSIM_CACHE=str(cache), PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, str(EX / "api.py"), str(out)], capture_output=True, text=True,
                          env=env, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    printed = dict(re.findall(r"^  (\w+)\s+(\S+)$", proc.stdout, re.M))
    whole = simulated["sections"]["3/3"]
    for name in ("mean_cm", "nstd", "coverage"):
        assert float(printed[name]) == pytest.approx(whole[name], rel=1e-3), name
    assert float(printed["nstd_1_3"]) == pytest.approx(simulated["sections"]["1/3"]["nstd"], rel=1e-3)
    best = df.sort_values("nstd").iloc[0]
    assert best["run_id"] in proc.stdout                              # the pandas part ran on the dataset
