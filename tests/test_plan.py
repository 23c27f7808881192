"""`shotsim plan` end to end on the default tunnel (planner.plan): plan.json against FK, the robot link's checks
and the collision model; joints.csv and the RAPID module parsed back; --from a sweep dataset with two
sections; bad input exits 2 with one line."""
import json
import os
import re

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cli_util import assert_one_error_line, call

STRAIGHT = {"path": "straight", "speed": 0.4}
CAR = ["--car-y", "-0.8", "--breaks", "100"]        # breaks: robust to cell changes; this car position needs none


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    d = tmp_path_factory.mktemp("plan")
    (d / "p.json").write_text(json.dumps({"params": STRAIGHT}))
    rc, out, err = call(["plan", "--params", d / "p.json", "--out", d / "out", *CAR])
    assert rc == 0, err
    with open(d / "out" / "plan.json") as f:
        plan = json.load(f)
    return d / "out", plan, out


@pytest.fixture(scope="module")
def robot_cell():
    from planner.cell import load_cell
    from planner.robot import load_robot
    return load_robot("irb6700"), load_cell()


def test_plan_json_structure_and_fk(planned, robot_cell):
    out, plan, stdout = planned
    robot, cell = robot_cell
    assert set(os.listdir(out)) >= {"plan.json", "joints.csv", "Shotcrete.mod", "report.txt", "path.png"}
    assert plan["robot"] == "irb6700" and plan["joint_names"] == list(robot.joint_names)
    assert np.allclose(plan["tool"], cell.flange_T_tcp)
    assert np.allclose(plan["base_pose"], cell.W_T_base(-0.8))
    assert plan["sections"][0]["car_y"] == -0.8 and plan["params"]["path"] == "straight"
    t = plan["targets"]
    q = np.array([x["joints"] for x in t])
    P = np.array([x["pose"] for x in t])
    assert np.allclose(np.asarray(plan["base_pose"]) @ robot.base_T_tcp(q, cell.flange_T_tcp), P, atol=1e-6)
    assert np.all(robot.in_limits(q))
    # execution: the first target by a joint move with the spray off, then linear moves with the spray on
    assert t[0]["motion"] == "joint" and not t[0]["spray"]
    lin = [x for x in t if x["motion"] == "linear"]
    assert all(x["spray"] and x["speed_mps"] == 0.4 for x in lin)
    assert all(not x["spray"] for x in t if x["motion"] == "joint")
    assert len(lin) >= 0.99 * len(t) and plan["search"]["method"] == "optimal"
    assert plan["search"]["seconds"] > 0 and plan["unreachable"] == []
    assert plan["search"]["joint_moves"] == 0                # one linear stretch over the whole section
    # the wall path: TCPs on the wall 1.5 m beyond the nozzle, from the +x wall over the crown
    assert P[0, 0, 3] > 3.0 and P[-1, 0, 3] < -3.0 and P[:, 2, 3].max() > 6.5
    assert "targets" in stdout and "search" in stdout


def test_plan_passes_robot_link_checks_and_collisions(planned, robot_cell, default_scene):
    out, plan, _ = planned
    robot, cell = robot_cell
    from planner.collision import CollisionWorld
    from robot_link.joint_plan import check_plan, load_plan, robot_limits
    import trimesh

    p = load_plan(str(out))
    check_plan(p, robot_limits("irb6700"))                 # limits and the 60 deg jump bound
    assert p.n == len(plan["targets"])
    world = CollisionWorld(robot, cell, trimesh.Trimesh(default_scene.vertices, default_scene.faces, process=False),
                           car_y=-0.8)
    q = np.array([x["joints"] for x in plan["targets"]])
    mid = 0.5 * (q[1:] + q[:-1])                           # between targets too (steps are < 0.1 rad)
    assert not world.in_collision(np.vstack([q, mid])).any()


def test_joints_csv_round_trip(planned):
    from planner.export import read_joints_csv
    out, plan, _ = planned
    c = read_joints_csv(str(out / "joints.csv"))
    assert np.allclose(c["joints"], [x["joints"] for x in plan["targets"]], atol=1e-8)
    assert np.allclose(c["xyz"], [np.asarray(x["pose"])[:3, 3] for x in plan["targets"]], atol=1e-6)
    assert list(c["motion"]) == [x["motion"] for x in plan["targets"]]


def test_rapid_module_matches_plan(planned, robot_cell):
    from scipy.spatial.transform import Rotation
    out, plan, _ = planned
    robot, _ = robot_cell
    text = (out / "Shotcrete.mod").read_text()
    assert text.startswith("MODULE Shotcrete") and text.rstrip().endswith("ENDMODULE")
    rob = dict(re.findall(r"CONST robtarget (\w+) := (\[.*\]);", text))
    jt = dict(re.findall(r"CONST jointtarget (\w+) := (\[.*\]);", text))
    moves = re.findall(r"^\s*(MoveL|TriggL|MoveAbsJ) (\w+),", text, re.M)
    kinds = ["joint" if m == "MoveAbsJ" else "linear" for m, _ in moves]
    assert {m for m, _ in moves} == {"TriggL", "MoveAbsJ"} and plan["flow"]["follows_speed"]   # the flow follows
    assert kinds == [x["motion"] for x in plan["targets"]]
    base = np.asarray(plan["base_pose"])
    for (m, name), t in list(zip(moves, plan["targets"]))[::37]:
        if m == "MoveAbsJ":
            deg = json.loads(jt[name].replace("9E9", "9e9"))[0]
            assert np.allclose(np.radians(deg), t["joints"], atol=1e-5)
            continue
        pos, quat, conf, _ = json.loads(rob[name].replace("9E9", "9e9"))
        T = np.linalg.solve(base, np.asarray(t["pose"]))
        assert np.allclose(np.asarray(pos) / 1e3, T[:3, 3], atol=1e-5)
        w, x, y, z = quat
        assert np.allclose(Rotation.from_quat([x, y, z, w]).as_matrix(), T[:3, :3], atol=1e-5)
        q = np.asarray(t["joints"])
        assert conf[:3] == [int(np.floor(q[i] / (np.pi / 2))) for i in (0, 3, 5)]
        assert conf[3] % 2 == int(q[4] < 0)
    # the pump: on before the first MoveL of a run, off before every joint move and at the end
    body = text[text.index("PROC main()"):]
    seq = re.findall(r"SetDO doShotcretePump, ([01])|(MoveL|TriggL|MoveAbsJ) ", body)
    state = None
    for val, mv in seq:
        if val:
            state = val
        elif mv in ("MoveL", "TriggL"):
            assert state == "1"
        else:
            assert state == "0"
    assert state == "0"


def test_report_and_picture(planned):
    out, plan, _ = planned
    rep = (out / "report.txt").read_text()
    assert f"{len(plan['targets'])} targets" in rep and "search optimal" in rep and "unreachable" in rep
    png = (out / "path.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert int.from_bytes(png[16:20], "big") == 1600 and int.from_bytes(png[20:24], "big") == 900


def test_plan_from_sweep_two_sections(tmp_path, default_scene):
    from sweeps.dataset import metrics_schema
    from test_results import crafted_row
    d = tmp_path / "ds"
    rows = [crafted_row("r1", path="straight", speed=0.3, mean=5.1, cov=0.95, nstd=0.3),
            crafted_row("r2", path="straight", speed=0.45, mean=5.0, cov=0.95, nstd=0.2),   # the best
            crafted_row("r3", path="straight", speed=0.2, mean=7.0, cov=0.99, nstd=0.1)]    # mean off target
    os.makedirs(d / "metrics")
    pq.write_table(pa.Table.from_pylist(rows, schema=metrics_schema()), d / "metrics" / "part-0.parquet")
    (d / "sweep.json").write_text(json.dumps({"identity": {"mesh_sha256": default_scene.mesh_sha256},
                                              "mesh": {"scene_cache": "default", "units": "m"}}))
    rc, out, err = call(["plan", "--from", d, "--sections", 2, "--increment", 1.5, "--out", tmp_path / "o", *CAR])
    assert rc == 0, err
    plan = json.loads((tmp_path / "o" / "plan.json").read_text())
    assert plan["params"]["speed"] == 0.45
    assert [s["car_y"] for s in plan["sections"]] == [-0.8, -2.3]
    sec = np.array([t["section"] for t in plan["targets"]])
    assert list(np.unique(sec)) == [0, 1] and np.all(np.diff(sec) >= 0)
    first1 = int(np.argmax(sec == 1))
    assert plan["targets"][first1]["motion"] == "joint" and not plan["targets"][first1]["spray"]
    y = np.array([np.asarray(t["pose"])[1, 3] for t in plan["targets"]])
    via = np.array([t["via"] for t in plan["targets"]])
    assert np.allclose(y[(sec == 0) & ~via], 0.0, atol=1e-6) and np.allclose(y[(sec == 1) & ~via], -1.5, atol=1e-6)
    # each section's base pose moves with the car
    assert np.allclose(np.asarray(plan["sections"][1]["base_pose"])[1, 3], -2.3)


def _write_mesh(path, scale=1.0, nan=False, hole=False):
    from planner.mesh_io import save_mesh
    from planner.tunnel import make_tunnel
    import trimesh
    m = make_tunnel(length=2.0, face_area_cm2=40.0, seed=3)
    v, f = np.array(m.vertices) * scale, np.array(m.faces)
    if nan:
        v[10] = np.nan
    if hole:
        c = v[f].mean(axis=1)
        f = f[~((np.abs(c[:, 1]) < 0.3) & (c[:, 2] > 5.5))]
    save_mesh(trimesh.Trimesh(v, f, process=False), path)


@pytest.mark.parametrize("case,needle", [
    ("mm", "mm"), ("nan", "NaN"), ("hole", "hole"), ("params", "speed"), ("unreachable", "reachable"),
    ("sections", "increment"), ("json", "JSON")])
def test_bad_input_one_line_exit_2(tmp_path, case, needle):
    good = tmp_path / "p.json"
    good.write_text(json.dumps(STRAIGHT))
    argv = ["plan", "--params", good, "--out", tmp_path / "o"]
    if case in ("mm", "nan", "hole"):
        mesh = tmp_path / f"{case}.ply"
        _write_mesh(mesh, scale=1000.0 if case == "mm" else 1.0, nan=case == "nan", hole=case == "hole")
        argv += ["--mesh", mesh]
    elif case == "params":
        good.write_text(json.dumps({"path": "straight", "speed": -1}))
    elif case == "json":
        good.write_text("{not json")
    elif case == "unreachable":
        argv += ["--robot", "irb1200", "--car-y", "-3.9"]
    elif case == "sections":
        argv += ["--sections", "2"]
    rc, _, err = call(argv)
    assert_one_error_line(rc, err, needle)


def test_rolled_keeps_positions_and_spray_axes():
    from planner.plan import _rolled
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation
    T = np.tile(np.eye(4), (5, 1, 1))
    T[:, :3, :3] = Rotation.random(5, random_state=1).as_matrix()
    T[:, :3, 3] = rng.normal(size=(5, 3))
    R = _rolled(T, 60.0)
    np.testing.assert_allclose(R[:, :3, 2:], T[:, :3, 2:], atol=1e-12)         # z axis and position
    cos = np.einsum("ij,ij->i", R[:, :3, 0], T[:, :3, 0])
    np.testing.assert_allclose(cos, 0.5, atol=1e-12)
    assert _rolled(T, 0.0) is T


def test_section_retried_with_a_roll_offset(default_scene, robot_cell, monkeypatch):
    """When the path's own frames give no joint path, the section is planned turned about the spray axis; the
    plan says by how much and its poses are the rolled ones."""
    import planner.plan as pp
    from planner.search import NoSolution
    from shotsim import Trajectory

    robot, cell = robot_cell
    real, tried = pp._plan_section, []

    def fail_unrolled(mp, T_path, car_y, roll, *a):
        tried.append(roll)
        if roll == 0.0:
            raise NoSolution("crafted: no joint path for the unrolled frames")
        return real(mp, T_path, car_y, roll, *a)

    monkeypatch.setattr(pp, "_plan_section", fail_unrolled)
    traj = Trajectory(path="straight", speed=0.4)
    [sp] = pp.plan_sections(default_scene, traj, robot, cell, collisions=False, breaks=None)
    assert tried[:2] == [0.0, pp.ROLL_OFFSETS_DEG[1]] and sp.roll_deg == pp.ROLL_OFFSETS_DEG[1]
    z = sp.W_T_tcp[:, :3, 2]
    assert np.allclose(np.linalg.norm(z, axis=1), 1.0)
    from planner.export import plan_dict
    d = plan_dict(robot, cell, [sp], traj)
    assert d["sections"][0]["roll_deg"] == pp.ROLL_OFFSETS_DEG[1]
    tried.clear()
    monkeypatch.setattr(pp, "_plan_section", lambda *a: (tried.append(a[3]), (_ for _ in ()).throw(
        NoSolution("crafted: never"))))
    with pytest.raises(NoSolution, match="every roll offset"):
        pp.plan_sections(default_scene, traj, robot, cell, collisions=False)
    assert tried == list(pp.ROLL_OFFSETS_DEG)
    tried.clear()                                 # nothing reachable at all (the class, not its text): no roll tried
    monkeypatch.setattr(pp, "_plan_section", lambda *a: (tried.append(a[3]), (_ for _ in ()).throw(
        pp.Unreachable("crafted: every target out of reach"))))
    with pytest.raises(pp.Unreachable, match="crafted: every target out of reach"):
        pp.plan_sections(default_scene, traj, robot, cell, collisions=False)
    assert tried == [0.0]


def test_slowdowns_flow_and_roll_in_the_plan(planned, robot_cell):
    """plan.json's `flow` (on by default) and `slowdowns` against the robot's bounds recomputed from the plan's
    own joints (planner.speed_limits at the plan's look-ahead): the targets above v_max are the stretches' targets,
    the extra time is the sum of dl / v_max - dl / v there; report.txt says it; the roll is one of the choices."""
    from planner.plan import ROLL_CHOICES_DEG
    from planner.slowdowns import MAX_LISTED
    from planner.speed_limits import speed_bounds

    out, plan, stdout = planned
    robot, cell = robot_cell
    assert plan["flow"] == {"follows_speed": True, "response_s": 0.3, "scale_lag_s": 0.3, "dip_lag_s": 0.3,
                            "rate_max": 1.0}
    sd = plan["slowdowns"]
    t = [x for x in plan["targets"] if not x["via"]]
    q = np.array([x["joints"] for x in t])
    b = speed_bounds(robot, cell.flange_T_tcp, q, lookahead_m=sd["lookahead_m"])
    v = np.array([x["speed_mps"] for x in t])
    over = (v > b.v_max * (1 + 1e-9)) & np.r_[False, np.ones(len(t) - 1, bool)]
    assert over.any() and sd["count"] <= MAX_LISTED
    assert sum(s["last"] - s["first"] + 1 for s in sd["stretches"]) == over.sum()
    dl = np.r_[0.0, np.diff(b.l)]
    assert sd["extra_s"] == pytest.approx(np.sum((dl / b.v_max - dl / v)[over]), rel=1e-9)
    assert sd["length_m"] == pytest.approx(dl[over].sum()) and 0 < sd["share"] < 1
    s0 = sd["stretches"][0]
    assert s0["achievable_mps"] < s0["planned_mps"] and s0["achievable_s"] > s0["planned_s"]
    assert s0["limit"] in ("speed", "acceleration") and 1 <= s0["joint"] <= 6
    assert "slow-downs (the robot's joint limits below the planned TCP speed)" in (out / "report.txt").read_text()
    assert plan["sections"][0]["roll_deg"] in ROLL_CHOICES_DEG


def test_roll_fastest_keeps_the_least_slowed_offset(default_scene, robot_cell):
    """roll "fastest": the first section planned at every ROLL_CHOICES_DEG offset; the one kept has the least
    time at the robot's limits (roll_cost) of all of them, each planned on its own."""
    import planner.plan as pp
    from planner.search import NoSolution
    from shotsim import Trajectory

    robot, cell = robot_cell
    traj = Trajectory(path="straight", speed=0.4)
    tm = {}
    [sp] = pp.plan_sections(default_scene, traj, robot, cell, collisions=False, roll="fastest", timings=tm)
    costs = {}
    for r in pp.ROLL_CHOICES_DEG:
        try:
            costs[r] = pp.roll_cost(robot, cell, _at_roll(pp, default_scene, traj, robot, cell, r), traj.speed)
        except NoSolution:
            continue
    assert len(costs) >= 2 and tm["roll"] > 0
    assert sp.roll_deg == min(costs, key=lambda r: (costs[r], pp.ROLL_CHOICES_DEG.index(r)))
    assert pp.roll_cost(robot, cell, sp, traj.speed) == pytest.approx(min(costs.values()))
    with pytest.raises(ValueError, match="roll must be one of"):
        pp.plan_sections(default_scene, traj, robot, cell, roll="best")


def _at_roll(pp, scene, traj, robot, cell, roll):
    """The first section planned with every target turned by `roll` (deg) about its spray axis."""
    from planner.mesh_path import Wall, section_paths

    [mp] = section_paths(Wall.from_scene(scene), traj, sections=1, increment=0.0, ground_z=scene.ground_z)
    return pp._plan_section(mp, pp._rolled(mp.W_T_tcp, roll), cell.car_y, roll, robot, cell, traj.speed,
                            pp.PlanOptions(collisions=False), None,
                            {k: 0.0 for k in ("ik", "correction", "collisions", "search")})


def test_flow_flags(tmp_path):
    """--no-flow-follows-speed writes MoveL moves and `flow` off; --flow-follows-speed with pump sync: one line,
    exit 2, before any planning."""
    p = tmp_path / "p.json"
    p.write_text(json.dumps(STRAIGHT))
    rc, _, err = call(["plan", "--params", p, "--no-flow-follows-speed", "--roll", "first", "--out", tmp_path / "o",
                       *CAR])
    assert rc == 0, err
    assert json.loads((tmp_path / "o" / "plan.json").read_text())["flow"] == {"follows_speed": False}
    text = (tmp_path / "o" / "Shotcrete.mod").read_text()
    assert "TriggL p" not in text and "MoveL p" in text and "aoPumpRate" not in text
    p.write_text(json.dumps({**STRAIGHT, "off_speed_factor": 0.5}))
    rc, _, err = call(["plan", "--params", p, "--flow-follows-speed", "--out", tmp_path / "o2"])
    assert_one_error_line(rc, err, "exclude each other")
