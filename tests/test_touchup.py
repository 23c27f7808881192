"""The touch-up of a measured layer (planner.touchup, planner.touchup_plan, `shotsim touchup`): from a layer failing
bane-nor (a 6.5 cm layer with a 1.5 cm patch of about 1 x 1.3 m on the wall), the predicted layer after the
touch-up passes, the concrete pumped is at most 1.2 x the missing volume plus its predicted rebound (missing / (1 -
R), R the model's rebound on that surface), every pass is reachable and collision-free for the robot. With two
patches on opposite walls at different chainages, the command's one plan (plan.json, Shotcrete.mod): round trip
through robot_link's reader and joints.csv, RAPID as the controller reads it (tests/rapid_check.py), every
target and every transit move (car travel, joint moves with the spray off) reachable and collision-free by an
independent check with planner.collision, executed by the robot emulator over a real socket, the executed layer
passing bane-nor. A transit across the tunnel where the direct joint move and every corner collide goes through a
retract along the spray axis and a via route, collision-free by an independent check. Bad input (no minimum, a requirement no touch-up meets, no mesh, a measured layer that does not
match its mesh) gets one line and exit 2."""
from __future__ import annotations

import json

import numpy as np
import pytest

from cli_util import assert_one_error_line, cache, call, work, write_measured_dir  # noqa: F401  (fixtures)


# a calibrated model's efficiency and rebound on concrete: 15 % of what is pumped does not stay, so the strict
# bound (1.2 x missing / (1 - R)) leaves the passes 2 % for overspray
PARAMS = dict(efficiency=0.85, rebound_concrete=0.05)


def _failing_layer(scene):
    c = scene.face_centroids
    th = np.arctan2(c[:, 2] - 2.55, c[:, 0])
    wall = c[:, 2] > 0.4
    h = np.where(wall, 0.065, np.nan)
    h[(np.abs(th - 0.6) < 0.35) & (c[:, 1] > -0.6) & (c[:, 1] < 0.5)] = 0.015
    return h, wall


@pytest.fixture(scope="module")
def planned(coarse_scene):
    from planner import touchup as tu
    from shotsim import Simulator, SprayParams
    from shotsim.goal import Goal

    h, wall = _failing_layer(coarse_scene)
    sim = Simulator(coarse_scene)
    params = SprayParams.of(**PARAMS)
    return sim, h, wall, tu.touchup(sim, h, Goal.preset("bane-nor"), params, mask=wall)


def test_touchup_makes_the_layer_pass(planned):
    sim, h, wall, r = planned
    assert not r["before"]["passes"] and r["before"]["min_m2_cm"] < 4.0
    assert r["after"]["passes"] and r["after"]["min_m2_cm"] >= 4.0 and r["after"]["mean_cm"] >= 6.0
    assert len(r["passes"]) >= 1
    # only the thin patch gets concrete: the faces far from it keep their layer
    added = r["predicted_m"] - np.nan_to_num(h)
    far = wall & (np.nan_to_num(h) > 0.06)
    c = sim.scene.face_centroids
    assert np.all(added >= -1e-9)
    assert np.median(added[far]) == 0.0
    # the deposit on the patch is the pass's: added volume in place = the patch's share of what was pumped
    a = sim.scene.face_areas
    assert r["in_place_m3"] == pytest.approx(float(np.sum(added * a)))
    assert c.shape[0] == added.shape[0]


def test_touchup_concrete_within_its_bound(planned):
    """The strict reading: pumped <= 1.2 x missing / (1 - R), R the rebound on each face (rock and concrete);
    with the efficiency's loss too, e (1 - R), the bound is looser still."""
    sim, h, wall, r = planned
    from planner.touchup import face_rebound
    from shotsim import SprayParams

    assert r["missing_m3"] > 0
    R = face_rebound(sim.scene, SprayParams.of(**PARAMS), np.nan_to_num(h))
    deficit = np.where(wall, np.maximum(r["target_m"] - np.nan_to_num(h), 0.0), 0.0)
    a = sim.scene.face_areas
    assert r["missing_over_rebound_m3"] == pytest.approx(float(np.sum(deficit * a / (1 - R))), rel=1e-9)
    assert r["missing_m3"] < r["missing_over_rebound_m3"] <= r["missing_with_rebound_m3"]
    assert r["added_m3"] <= 1.2 * r["missing_over_rebound_m3"], r
    assert r["added_m3"] >= 0.99 * r["missing_with_rebound_m3"]     # no better than the efficiency allows
    assert r["added_m3"] >= r["in_place_m3"]                        # pumped = in place + rebound
    # the overspray: what the passes deposit off the patch faces is at most OVERSPRAY_MAX of it (the programme's
    # spill row, in its linear model; here as run at the programmed speeds)
    from planner.touchup import OVERSPRAY_MAX

    added = (r["predicted_m"] - np.nan_to_num(h)) * a
    patch = np.zeros(len(a), bool)
    for p in r["passes"]:
        patch[p.faces] = True
    assert added[~patch].sum() <= OVERSPRAY_MAX * added.sum() + 1e-12


def test_shallow_deficit_turns_the_pump_down(planned):
    """A shallow patch: 5.8 cm in a 6.5 cm layer against min >= 6.1 cm per m² (a 6 mm deficit with the margin):
    at 4 L/s a pass at the top speed lays about twice that. The touch-up turns the one pump set-point down
    (FLOW_SHARES, FLOW_MIN_SHARE at most); the concrete then keeps the strict bound, where the pump held at
    4 L/s (flow_min_lps = flow_lps) runs its pass at the top speed on rows further apart and still pumps more.
    A deep patch (the module's) keeps the flow asked for."""
    from planner import touchup as tu
    from shotsim import SprayParams
    from shotsim.goal import Goal

    sim, h, wall, deep = planned
    assert deep["flow_lps"] == 4.0
    shallow = np.where(np.nan_to_num(h) == 0.015, 0.058, h)
    goal, params = Goal.parse("mean>=6cm,min>=6.1cm/m2"), SprayParams.of(**PARAMS)
    r = tu.touchup(sim, shallow, goal, params, mask=wall)
    held = tu.touchup(sim, shallow, goal, params, mask=wall, flow_min_lps=4.0)
    assert tu.FLOW_MIN_SHARE * 4.0 <= r["flow_lps"] < 4.0 and held["flow_lps"] == 4.0
    lo, top = tu.SPEED_RANGE_MPS
    assert all(np.all(p.knots_mps == top) for p in held["passes"])          # the least it can lay, everywhere
    for x in (r, held):
        assert x["after"]["passes"], x["after"]
        assert all(lo <= p.knots_mps.min() and p.knots_mps.max() == p.speed_mps <= top for p in x["passes"])
    assert r["added_m3"] <= 1.2 * r["missing_over_rebound_m3"], r
    assert held["added_m3"] > 1.2 * r["added_m3"]
    # each pass pumps its flow for its time: volume = flow x the sum of segment length / programmed speed
    for p in r["passes"]:
        tcp, _, v = tu.pass_polyline(p)
        t = np.sum(np.linalg.norm(np.diff(tcp, axis=0), axis=1) / v)
        assert len(tcp) == p.repeats * (len(p.tcp) - 1) + 1 and v.shape == (len(tcp) - 1,)
        assert p.volume_m3 == pytest.approx(r["flow_lps"] * 1e-3 * t, rel=1e-12)


def test_touchup_passes_are_reachable_and_collision_free(planned, coarse_scene):
    from planner.touchup import robot_check

    _, _, _, r = planned
    checks = robot_check(coarse_scene, r["passes"])
    assert checks and all(x["reachable_corrected"] == 1.0 for x in checks), checks


def test_touchup_command_and_bad_input(coarse_scene, work, tmp_path):
    h, wall = _failing_layer(coarse_scene)
    d = write_measured_dir(work / "measured-thin", coarse_scene, np.where(wall, h, np.nan),
                           np.full(coarse_scene.n_faces, 0.002))
    out = work / "touchup"
    rc, stdout, err = call(["touchup", "--measured", d, "--require", "bane-nor", "--out", out, "--no-collisions"])
    assert rc == 0, err
    doc = json.loads((out / "touchup.json").read_text())
    assert doc["after"]["passes"] and not doc["before"]["passes"]
    assert doc["concrete"]["ratio"] <= 1.2
    assert (out / "passes.csv").read_text().startswith("pass,tcp_x")
    assert np.load(out / "predicted.npy").shape == (coarse_scene.n_faces,)
    rc, _, err = call(["touchup", "--measured", d, "--require", "mean>=6cm", "--out", tmp_path / "a"])
    assert_one_error_line(rc, err, "no minimum")
    rc, _, err = call(["touchup", "--measured", d, "--require", "min>=4cm,max<=3cm", "--out", tmp_path / "b",
                       "--no-collisions"])
    assert_one_error_line(rc, err, "no touch-up meets")
    rc, _, err = call(["touchup", "--measured", tmp_path, "--out", tmp_path / "c"])
    assert_one_error_line(rc, err, "mesh.ply")
    import pyarrow.parquet as pq                        # a measured layer that is not its mesh's
    bad = write_measured_dir(tmp_path / "bad", coarse_scene, np.where(wall, h, np.nan),
                             np.full(coarse_scene.n_faces, 0.002))
    pq.write_table(pq.read_table(bad / "thickness.parquet").slice(0, coarse_scene.n_faces - 7),
                   bad / "thickness.parquet")
    rc, _, err = call(["touchup", "--measured", bad, "--out", tmp_path / "d", "--no-collisions"])
    assert_one_error_line(rc, err, "faces but the run's mesh has")


# ------------------------------------------------------------------------------------------ the joined plan
def _two_patches(scene):
    """A 6.5 cm layer with a 1.5 cm patch on the right wall at y -0.9..-0.1 m and a 2 cm one on the left wall
    at y 0.1..0.9 m: two passes, the car moving between them and the arm crossing the tunnel."""
    c = scene.face_centroids
    th = np.arctan2(c[:, 2] - 2.55, c[:, 0])
    wall = c[:, 2] > 0.4
    h = np.where(wall, 0.065, np.nan)
    h[(np.abs(th - 0.6) < 0.35) & (c[:, 1] > -0.9) & (c[:, 1] < -0.1)] = 0.015
    h[(np.abs(th - (np.pi - 0.6)) < 0.35) & (c[:, 1] > 0.1) & (c[:, 1] < 0.9)] = 0.02
    return h, wall


@pytest.fixture(scope="module")
def joined(coarse_scene, work):
    """`shotsim touchup` (collisions checked) of the two-patch layer: (out dir, touchup.json, plan.json)."""
    h, wall = _two_patches(coarse_scene)
    d = write_measured_dir(work / "measured-two", coarse_scene, np.where(wall, h, np.nan),
                           np.full(coarse_scene.n_faces, 0.002))
    out = work / "touchup-two"
    rc, _, err = call(["touchup", "--measured", d, "--out", out])
    assert rc == 0, err
    return out, json.loads((out / "touchup.json").read_text()), json.loads((out / "plan.json").read_text())


def test_joined_plan_round_trips(joined):
    """plan.json through robot_link's reader (limits and jump bound too) and joints.csv: two sections, one per
    pass, each pass's linear moves at its own speed with the spray on, every other move with it off."""
    from planner.export import read_joints_csv
    from robot_link.joint_plan import check_plan, load_plan, robot_limits

    out, doc, plan = joined
    assert len(doc["passes"]) == 2 and len(plan["sections"]) == 2 and doc["plan"]["sections"] == 2
    p = load_plan(str(out))
    check_plan(p, robot_limits(p.robot))
    assert p.n == len(plan["targets"]) == doc["plan"]["targets"]
    assert np.allclose(p.joints, [t["joints"] for t in plan["targets"]])
    assert np.array_equal(p.spray, p.linear) and p.flow is not None          # the flow follows the TCP speed
    speeds = {x["section"]: x["speed_mps"] for x in plan["touchup"]["passes"]}
    assert sorted(speeds.values()) == pytest.approx(sorted(x["speed_mps"] for x in doc["passes"]))
    knots = plan["speed_schedule"]["section_knots"]
    for s, v in speeds.items():                  # each pass's speeds: its knots, topping at its speed_mps
        sel = p.linear & (p.section == s)
        assert sel.sum() > 10 and p.speed[sel].max() == pytest.approx(v, rel=1e-9)
        assert 0.05 - 1e-9 <= p.speed[sel].min() and max(knots[s]) * plan["params"]["speed"] == pytest.approx(v)
    j = read_joints_csv(str(out / "joints.csv"))
    assert np.allclose(j["joints"], p.joints, atol=1e-8) and np.array_equal(j["spray"], p.spray)
    assert plan["unreachable"] == [] and doc["plan"]["unreachable"] == 0
    # the pump's one set-point: the flow the passes are sized for, in plan.json and in the RAPID module's header
    assert plan["params"]["flow_high"] == doc["concrete"]["flow_lps"]
    mod = (out / "Shotcrete.mod").read_text()
    assert f"! The pump's nominal rate: {doc['concrete']['flow_lps']:.2f} L/s (plan.json params.flow_high)." in mod


def test_joined_plan_rapid_reads_as_the_plan(joined):
    """Shotcrete.mod replayed as the controller reads it matches plan.json move by move (kind, pump, speed,
    flow events, zones, robtargets by the URDF's FK, jointtargets, an operator stop before the second pass)."""
    from rapid_check import compare, problems, replay

    out, _, plan = joined
    files = {f.name: f.read_text() for f in sorted(out.glob("*.mod"))}
    r = compare(replay(files), plan)
    assert problems(r) == [], problems(r)
    assert r["moves"] == len(plan["targets"]) and len(r["stops"]) == 1


def test_joined_plan_collision_free_end_to_end(joined, coarse_scene):
    """Every target's pose is the FK of its joints, and nothing collides along the whole plan, checked apart from
    the planner's search: every target, the joint samples of every joint move (the transit's, spray off) at its
    car position, and the pose held while the car travels between the passes (every 10 cm)."""
    import trimesh

    from planner.cell import default_cell
    from planner.collision import CollisionWorld
    from planner.robot import load_robot

    out, doc, plan = joined
    robot = load_robot(plan["robot"])
    cell = default_cell(plan["robot"])
    mesh = trimesh.Trimesh(coarse_scene.vertices, coarse_scene.faces, process=False)
    car = {s["index"]: s["car_y"] for s in plan["sections"]}
    assert abs(car[1] - car[0]) > 0.5 and len(doc["plan"]["transits"]) == 1
    worlds = {}

    def hits(q, y):
        if y not in worlds:
            worlds[y] = CollisionWorld(robot, cell, mesh, car_y=y)
        return worlds[y].in_collision(np.atleast_2d(q))

    tg = plan["targets"]
    q = np.array([t["joints"] for t in tg])
    for t in tg:
        P = cell.W_T_base(car[t["section"]]) @ robot.base_T_tcp(np.array(t["joints"]), np.array(plan["tool"]))
        assert np.allclose(P, t["pose"], atol=1e-6)
    for s, y in car.items():
        sel = np.array([t["section"] == s for t in tg])
        assert not hits(q[sel], y).any()
    for i in range(1, len(tg)):
        if tg[i]["motion"] == "joint":
            qs = q[i - 1] + (q[i] - q[i - 1]) * np.linspace(0, 1, 60)[:, None]
            assert not hits(qs, car[tg[i]["section"]]).any(), i
    k = max(i for i, t in enumerate(tg) if t["section"] == plan["sections"][0]["index"])
    y0, y1 = car[plan["sections"][0]["index"]], car[plan["sections"][1]["index"]]
    for y in np.linspace(y0, y1, int(abs(y1 - y0) / 0.1) + 2):
        assert not hits(q[k], float(y)).any(), y


def test_joined_plan_executed_by_the_emulator(joined, coarse_scene):
    """The plan sent to the robot emulator over a real socket: every point executed, the robot time that of
    the in-process execution touchup.json reports; the executed layer (executed.npy) passes bane-nor, pumps no
    more than the plan's passes and stays within 1.2 x missing / (1 - R)."""
    import math

    from robot_link.emulator import Emulator
    from robot_link.joint_plan import load_plan
    from robot_link.options import EmulatorOptions, SenderOptions
    from robot_link.sender import Sender

    out, doc, plan = joined
    p = load_plan(str(out))
    em = Emulator(EmulatorOptions(port=0, time_scale=math.inf), plan=p).start()
    s = Sender(p, SenderOptions(role="client", port=em.port, batch=50, timeout_s=120))
    s.run()
    assert em.wait(30)
    em.stop()
    assert em.ex.reached == list(range(p.n))
    ex = doc["executed"]
    assert em.ex.t == pytest.approx(ex["robot_time_s"], rel=1e-6)
    assert ex["passes"] and ex["min_m2_cm"] >= 4.0 and ex["mean_cm"] >= 6.0 and doc["after"]["passes"]
    c = doc["concrete"]
    assert 0.8 * c["added_m3"] <= ex["pumped_m3"] <= c["added_m3"] * 1.001
    assert ex["pumped_m3"] <= 1.2 * c["missing_over_rebound_m3"] and c["ratio_strict"] <= 1.2
    layer = np.load(out / "executed.npy")
    assert layer.shape == (coarse_scene.n_faces,) and np.nanmin(layer) >= 0.0


def test_transit_goes_round_what_the_direct_move_hits():
    """planner.touchup_plan's transit: where the direct joint move collides, the first corner of joint space
    whose legs are free is taken (a via), the held pose is checked along the car's way, and nothing free raises
    TransitError; the via becomes a spray-off joint target of the section before the car moves
    (planner.export.execution_targets' leave), with no joint step over the via bound."""
    from planner.export import MAX_VIA_STEP_RAD, execution_targets
    from planner.plan import SectionPlan
    from planner.robot import load_robot
    from planner.touchup_plan import TransitError, _transit

    q0, q1 = np.zeros(6), np.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    box = lambda q: (np.abs(q[:, 0] - 0.5) < 0.2) & (np.abs(q[:, 1] - 0.5) < 0.2)     # hit by the diagonal
    seen = []
    world_at = lambda y: (seen.append(y), lambda q: np.zeros(len(q), bool))[1]
    vias, checked = _transit(q0, q1, box, box, 0.0, 1.0, world_at, "a to b")
    assert len(vias) == 1 and np.allclose(vias[0], [1.0, 0, 0, 0, 0, 0]) and checked > 50
    assert seen == pytest.approx([0.25, 0.5, 0.75] * 2)    # every 25 cm of the car's 1 m: the direct try, the via
    vias, _ = _transit(q0, q1, None, None, 0.0, 1.0, world_at, "a to b")
    assert vias == []                                                          # nothing checked: direct
    with pytest.raises(TransitError, match="no collision-free transit a to b"):
        _transit(q0, q1, box, lambda q: np.ones(len(q), bool), 0.0, 0.0, world_at, "a to b")

    robot = load_robot("irb6700")
    T = np.tile(np.eye(4), (2, 1, 1))
    secs = [SectionPlan(k, 0.0, -0.8 - k, np.eye(4), T, np.array([q0, q0]) + k * q1, (), np.array(["none"] * 2),
                        np.zeros((0, 3)), None) for k in range(2)]
    tg = execution_targets(secs, speed=0.3, robot=robot, flange_T_tcp=np.eye(4),
                           leave={0: [np.r_[1.0, 0, 0, 0, 0, 0]]})
    j = np.array([t["joints"] for t in tg])
    i = next(i for i, t in enumerate(tg) if np.allclose(t["joints"], [1.0, 0, 0, 0, 0, 0]))
    assert tg[i]["via"] and not tg[i]["spray"] and tg[i]["motion"] == "joint" and tg[i]["section"] == 0
    assert all(t["section"] == 0 for t in tg[:i + 1]) and tg[-1]["section"] == 1
    assert np.max(np.abs(np.diff(j, axis=0))) <= MAX_VIA_STEP_RAD + 1e-12


def test_transit_retracts_where_no_corner_is_free(coarse_scene):
    """A transit across the tunnel (the nozzle at one wall, then at the other, the car still) with the real
    collision world: the direct joint move and every corner of joint space hit something, so the transit
    retracts the nozzle from the wall along its spray axis and goes through a via route; the route found is
    collision-free by an independent planner.collision check of its legs sampled every 5 mrad (four times
    finer than the transit's own), the retract moves the TCP back along the spray axis, and the plan's
    targets (execution_targets' leave) replay it with the spray off and no joint step over the via bound."""
    import trimesh

    from planner.cell import default_cell
    from planner.collision import CollisionWorld
    from planner.export import MAX_VIA_STEP_RAD, execution_targets
    from planner.plan import SectionPlan
    from planner.robot import load_robot
    from planner.touchup_plan import TRANSIT_CORNERS, TRANSIT_RETRACT_M, TransitError, _transit

    robot, cell = load_robot("irb6700"), default_cell("irb6700")
    mesh = trimesh.Trimesh(coarse_scene.vertices, coarse_scene.faces, process=False)
    hits = CollisionWorld(robot, cell, mesh, car_y=0.0).in_collision
    qa = np.array([1.4826, 1.1192, 0.2979, -3.229, 1.5511, -6.2697])     # spraying the left wall
    qb = np.array([-1.4064, 0.9312, 0.2631, 3.4601, 0.3509, 2.9656])     # the right wall's first pose

    def dense(q0, q1, step=0.005):
        n = max(int(np.ceil(np.max(np.abs(q1 - q0)) / step)), 1)
        return q0 + (q1 - q0) * np.linspace(0.0, 1.0, n + 1)[:, None]

    assert not hits(np.stack([qa, qb])).any() and hits(dense(qa, qb)).any()          # the direct move collides
    for c in TRANSIT_CORNERS:                                                        # and so does every corner
        qc = qa.copy()
        qc[list(c)] = qb[list(c)]
        assert hits(dense(qa, qc)).any() or hits(dense(qc, qb)).any(), c
    with pytest.raises(TransitError):                                                # the corners alone: none
        _transit(qa, qb, hits, hits, 0.0, 0.0, lambda y: hits, "a to b")
    vias, checked = _transit(qa, qb, hits, hits, 0.0, 0.0, lambda y: hits, "a to b", robot, cell.flange_T_tcp)
    assert 2 <= len(vias) <= 3 and checked > 1000
    pts = [qa] + vias + [qb]
    for q0, q1 in zip(pts[:-1], pts[1:]):
        assert robot.in_limits(q1) and not hits(dense(q0, q1)).any()
    Ta, Tr = robot.base_T_tcp(qa, cell.flange_T_tcp), robot.base_T_tcp(vias[0], cell.flange_T_tcp)
    back = Ta[:3, 3] - Tr[:3, 3]
    assert np.allclose(Tr[:3, :3], Ta[:3, :3], atol=1e-8)                           # the same orientation,
    assert np.linalg.norm(back) in [pytest.approx(d, abs=1e-8) for d in TRANSIT_RETRACT_M]
    assert np.allclose(back, np.linalg.norm(back) * Ta[:3, 2], atol=1e-8)          # back along the spray axis
    Tb, Trb = robot.base_T_tcp(qb, cell.flange_T_tcp), robot.base_T_tcp(vias[-1], cell.flange_T_tcp)
    assert np.allclose(Tb[:3, 3] - Trb[:3, 3], np.linalg.norm(back) * Tb[:3, 2], atol=1e-8)   # approach alike

    T = np.tile(np.eye(4), (1, 1, 1))
    secs = [SectionPlan(k, 0.0, 0.0, cell.W_T_base(0.0), T, q[None], (), np.array(["none"]), np.zeros((0, 3)),
                        None) for k, q in enumerate((qa, qb))]
    tg = execution_targets(secs, speed=0.3, robot=robot, flange_T_tcp=cell.flange_T_tcp, leave={0: vias})
    j = np.array([t["joints"] for t in tg])
    assert np.allclose(j[0], qa) and np.allclose(j[-1], qb) and tg[-1]["section"] == 1
    for v in vias:
        i = next(i for i, t in enumerate(tg) if np.allclose(t["joints"], v))
        assert tg[i]["via"] and not tg[i]["spray"] and tg[i]["motion"] == "joint" and tg[i]["section"] == 0
    assert np.max(np.abs(np.diff(j, axis=0))) <= MAX_VIA_STEP_RAD + 1e-12
    assert not hits(j).any()


# ------------------------------------------------------------------------------------------ the plan as executed
def test_pieces_cut_a_long_patch():
    """planner.touchup.pieces: a patch's faces cut across the tunnel into equal pieces no longer than the bound,
    every face in exactly one, the cuts between neighbours, none at the patch's own ends."""
    from planner.touchup import PASS_Y_MAX_M, pieces

    y = np.linspace(-2.3, 2.1, 441)
    out = pieces(y)
    assert len(out) == 3 and PASS_Y_MAX_M == 2.0
    assert sorted(np.concatenate([i for i, _ in out]).tolist()) == list(range(len(y)))
    (a, ca), (b, cb), (c, cc) = out
    assert ca == (None, pytest.approx(-2.3 + 4.4 / 3)) and cc == (pytest.approx(-2.3 + 8.8 / 3), None)
    assert cb == (ca[1], cc[0]) and y[a].max() <= ca[1] <= y[b].min() and y[b].max() <= cb[1] <= y[c].min()
    assert all(np.ptp(y[i]) <= 4.4 / 3 + 1e-9 for i, _ in out)
    assert [(list(i), k) for i, k in pieces(y[:5])] == [(list(range(5)), (None, None))]


@pytest.fixture(scope="module")
def long_crown():
    """A 4 m tunnel of 300 cm² faces with a 6.5 cm layer and a 3 cm band along the crown over its whole length:
    one patch longer than the robot reaches from one car position. (Simulator, layer (nf,) m, wall (nf,) bool)."""
    from planner.scene_build import build_scene
    from planner.tunnel import make_tunnel
    from shotsim import Simulator

    scene = build_scene(make_tunnel(length=4.0, face_area_cm2=300.0, seed=3), name="long-coarse")
    c = scene.face_centroids
    wall = c[:, 2] > 0.4
    h = np.where(wall, 0.065, np.nan)
    h[np.abs(np.arctan2(c[:, 2] - 2.55, c[:, 0]) - 0.5 * np.pi) < 0.2] = 0.03
    return Simulator(scene), h, wall


def test_touchup_as_executed_meets_the_requirement(long_crown):
    """A crown patch running the whole 4 m tunnel. As one pass (the touch-up before the pieces) with the car 0.8 m
    behind its centre, its prediction passes bane-nor but its plan as executed does not: the crown more than
    2 m ahead of the car is out of the robot's reach, the planner drops those targets and the far end stays
    thin (docs/calibrate.md "The touch-up as executed"). Cut into pieces no longer than PASS_Y_MAX_M along the
    tunnel, one pass each with its own car position behind the piece's centre: the robot reaches every target,
    and the plan as executed by the emulator's motion (results.touchup_rounds, round 1) passes bane-nor, as
    predicted; it pumps what the passes plan, within 1.2 x the missing volume plus its rebound."""
    from planner import touchup as tu
    from results.touchup_rounds import executed_touchup
    from shotsim import SprayParams
    from shotsim.goal import Goal

    sim, h, wall = long_crown
    cut = executed_touchup(sim, h, Goal.preset("bane-nor"), SprayParams.of(**PARAMS), judged=wall,
                           collisions=False)
    assert len(cut.rounds) == 1 and cut.rounds[0]["unreachable"] == 0 and cut.plan["unreachable"] == []
    assert cut.rounds[0]["predicted"]["passes"] and cut.executed["passes"], cut.rounds
    assert cut.executed["min_m2_cm"] >= 4.0 and cut.executed["mean_cm"] >= 6.0
    ps = cut.touchup["passes"]
    assert len(ps) == 2 and len({p.patch for p in ps}) == 1                    # 3.9 m in two pieces
    assert all(p.y_m[1] - p.y_m[0] <= tu.PASS_Y_MAX_M for p in ps)
    faces = np.concatenate([p.faces for p in ps])
    assert len(faces) == len(set(faces.tolist()))                              # each face in one piece
    cars = sorted(s.car_y for s in cut.tp.sections)
    assert cars[1] - cars[0] > 1.5 and cut.tp.transits[0]["car_move_m"] != 0.0
    t = cut.touchup
    assert 0.8 * t["added_m3"] <= cut.pumped_m3 <= 1.001 * t["added_m3"]
    assert t["added_m3"] <= 1.2 * t["missing_over_rebound_m3"], t


# ------------------------------------------------------------------------------------------ the dwell programme
def test_dwell_basis_is_the_raster_and_linear_in_dwell(planned):
    """planner.touchup.dwell_basis: the hats sum to the raster run at UNIT_SPEED_MPS (the layered model of
    shotsim.calibrate, here without rebound on concrete so that it is linear: equal up to float32 summation), each
    hat pumps its share of the raster's volume, and a raster run at the speeds of a smooth dwell profile x
    (planner.touchup.pass_steps, as the plan programs them) lays hats @ x within 0.5 % in sum and 8 % at p95 of
    the faces it reaches (face by face the steps, DT_S apart in time, fall elsewhere at another speed)."""
    from planner import touchup as tu
    from shotsim import SprayParams
    from shotsim.calibrate import predict_layer

    sim, h, wall, r = planned
    p = r["passes"][0]
    params = SprayParams.of(efficiency=0.85)
    layer0 = np.nan_to_num(h)
    hats, hat_m3 = tu.dwell_basis(sim, p.tcp, p.axis, params, layer0, 4.0)
    steps = tu._steps(p.tcp, p.axis, tu.UNIT_SPEED_MPS, 4.0)
    unit = predict_layer(sim, steps, params, layer0)
    K = hats.shape[1]
    length = float(np.sum(np.linalg.norm(np.diff(p.tcp, axis=0), axis=1)))
    assert K == int(np.ceil(length / tu.HAT_M - 1e-9)) + 1
    total = np.asarray(hats.sum(axis=1)).reshape(-1)
    assert np.allclose(total, unit, rtol=1e-4, atol=1e-4 * unit.max())
    assert hat_m3.sum() == pytest.approx(steps.volume.sum(), rel=1e-12) and np.all(hat_m3 > 0)
    x = 0.6 + 1.4 * np.sin(np.linspace(0.0, np.pi, K)) ** 2                  # dwell 0.6 .. 2.0, smooth
    raster = tu.Raster(p.patch, p.faces, p.tcp, p.axis, p.y_m, p.s_m, hats, hat_m3)
    q = tu._pass_of(raster, x, 1, 1.0, 4.0, np.zeros(len(h)), sim.scene.face_areas)
    lin = hats @ x
    ex = predict_layer(sim, tu.pass_steps([q], 4.0), params, layer0)
    a = sim.scene.face_areas
    assert np.sum(ex * a) == pytest.approx(np.sum(lin * a), rel=5e-3)
    assert q.volume_m3 == pytest.approx(float(hat_m3 @ x), rel=5e-3)
    reach = lin > 0.05 * lin.max()
    assert np.percentile(np.abs(ex - lin)[reach] / lin[reach], 95) < 0.08
    assert q.knots_mps.min() == pytest.approx(tu.UNIT_SPEED_MPS / 2.0, rel=1e-3) and \
        q.knots_mps.max() == pytest.approx(tu.UNIT_SPEED_MPS / 0.6, rel=1e-2)


def test_speed_follows_the_deficit(planned):
    """A patch whose layer grows from 0.5 cm at one end to 3.5 cm at the other: the pass runs slower where the
    deficit is deeper, and its layer follows it. Against the same raster at one speed that lays the same volume
    (the touch-up before the programme), the patch after it is more even (the spread of the layer over the
    patch's thin faces at most 0.95 x: 1.33 against 1.48 cm; most of it is the patch's edge, which the
    footprint does not reach from inside the inset) for at most 1 % more concrete."""
    from planner import touchup as tu
    from shotsim import SprayParams
    from shotsim.calibrate import predict_layer
    from shotsim.goal import Goal

    sim, h, wall, _ = planned
    scene = sim.scene
    c, a = scene.face_centroids, scene.face_areas
    th = np.arctan2(c[:, 2] - 2.55, c[:, 0])
    sel = (np.abs(th - 0.6) < 0.35) & (c[:, 1] > -0.6) & (c[:, 1] < 0.5)
    g = np.where(wall, 0.065, np.nan)
    g[sel] = 0.005 + 0.03 * (c[sel, 1] + 0.6) / 1.1
    params = SprayParams.of(**PARAMS)
    r = tu.touchup(sim, g, Goal.preset("bane-nor"), params, mask=wall)
    assert r["after"]["passes"] and len(r["passes"]) == 1
    p = r["passes"][0]
    tcp, _, v = tu.pass_polyline(p)
    y = tcp[1:, 1]
    assert np.corrcoef(y, v)[0, 1] > 0.5                      # faster where the layer is thicker (+y)
    assert v[y < -0.3].mean() < 0.8 * v[y > 0.2].mean()       # 0.34 against 0.48 m/s
    # the same raster at one speed laying the volume the programme put on the patch
    layer0 = np.nan_to_num(g)
    added = r["predicted_m"] - layer0
    patch = np.zeros(len(a), bool)
    patch[p.faces] = True
    one = tu._steps(p.tcp, p.axis, tu.UNIT_SPEED_MPS, r["flow_lps"])
    unit = predict_layer(sim, one, params, layer0)
    k = np.sum(added[patch] * a[patch]) / np.sum(unit[patch] * a[patch])
    flat = layer0 + k * unit
    after = layer0 + added
    d = np.maximum(r["target_m"] - layer0, 0.0)
    spread = lambda t: np.sqrt(np.average((t[patch & (d > 0)] - np.average(t[patch & (d > 0)],
                                                                          weights=a[patch & (d > 0)])) ** 2,
                                          weights=a[patch & (d > 0)]))
    assert spread(after) <= 0.95 * spread(flat), (spread(after), spread(flat))    # 1.33 against 1.48 cm
    assert r["added_m3"] <= 1.01 * k * one.volume.sum()


def test_programme_rows_are_the_requirements_cells(planned):
    """planner.touchup_lp.rule_rows on the module's layer against bane-nor: one minimum row per judged 1 m² cell
    (planner.layer_cells.cell_layer, as planner.compliance judges) whose mean is below 4 cm + margin, with the
    volume it lacks; no mean row (the layer's mean, 6.03 cm, holds 6 cm plus the mean's margin), one against
    mean >= 6.1 cm with the volume the mean lacks; one patch row with the patch's whole deficit volume."""
    from planner import touchup as tu
    from planner import touchup_lp as lp
    from planner.layer_cells import cell_layer, face_chart
    from shotsim.goal import Goal

    sim, h, wall, r = planned
    scene = sim.scene
    mask = wall & np.isfinite(h)
    deficit = np.where(mask, np.maximum(0.043 - np.nan_to_num(h), 0.0), 0.0)
    margin = 0.001
    rows = lp.rule_rows(scene, h, mask, Goal.preset("bane-nor"), deficit, tu.patch_cells(scene, deficit),
                        tu.patches(scene, deficit), margin_m=margin)
    cells = cell_layer(h, scene.face_areas, face_chart(scene.face_centroids, scene.axis_xz), mask=mask)
    short = np.isfinite(cells.mean_m) & (cells.mean_m < 0.04 + margin)
    assert short.sum() >= 1 and (rows.kind == "min").sum() == short.sum()
    want = np.sort(cells.valid_m2[short] * (0.04 + margin - cells.mean_m[short]))
    assert np.allclose(np.sort(rows.rhs[rows.kind == "min"]), want, rtol=1e-9)
    a = scene.face_areas
    mean = np.sum(a[mask] * h[mask]) / a[mask].sum()                        # 6.03 cm: the mean rule holds
    assert (rows.kind == "mean").sum() == 0
    more = lp.rule_rows(scene, h, mask, Goal.parse("mean>=6.1cm,min>=4cm/m2"), deficit,
                        tu.patch_cells(scene, deficit), tu.patches(scene, deficit), margin_m=margin)
    assert (more.kind == "mean").sum() == 1 and more.rhs[more.kind == "mean"][0] == pytest.approx(
        a[mask].sum() * (0.061 + lp.MEAN_MARGIN_SHARE * margin - mean), rel=1e-9)
    assert (rows.kind == "patch").sum() == 1 and rows.rhs[rows.kind == "patch"][0] == pytest.approx(
        float(np.sum(deficit * a)), rel=1e-9)
    assert np.all(rows.sign == 1)


def test_programme_solves_an_analytic_case():
    """planner.touchup_lp.solve on three faces and two hats (hat 0 lays 1 m on face 0 and 0.5 m on face 1 per
    unit dwell, hat 1 lays 1 m on face 2): rows face 0 >= 2 m, face 2 >= 0.5 m, face 1 <= 1.2 m (an upper
    bound), areas 1 m²: x = (2, 0.5) pumps 2 x 1 + 0.5 x 3 litres; with face 1 <= 0.5 m the rows conflict and the cheaper
    violation is taken (half a cubic metre over on the max row, not one short on the min row); bounds hold; a
    smoothness pair costs its difference."""
    from scipy import sparse

    from planner import touchup_lp as lp

    G = sparse.csc_matrix(np.array([[1.0, 0.0], [0.5, 0.0], [0.0, 1.0]]))
    W = sparse.csr_matrix(np.eye(3)[[0, 2, 1]])
    cost = np.array([1.0, 3.0]) * 1e-3
    rows = lp.Rows(W, np.array([2.0, 0.5, 1.2]), np.array([1, 1, -1]),
                   np.array(["min", "min", "max"], dtype=object))
    sol = lp.solve(rows, G, cost, np.zeros(2), np.full(2, 10.0))
    assert np.allclose(sol.x, [2.0, 0.5], atol=1e-9) and np.allclose(sol.slack, 0.0, atol=1e-12)
    assert sol.pumped_m3 == pytest.approx(3.5e-3) and sol.objective_m3 == pytest.approx(3.5e-3)
    tight = rows._replace(rhs=np.array([2.0, 0.5, 0.5]))
    sol = lp.solve(tight, G, cost, np.zeros(2), np.full(2, 10.0))
    # face 1 <= 0.5 allows x0 <= 1: either face 0 short by 1 (min row, PENALTY) or face 1 over by 0.5
    # (max row, PENALTY): the max row's half litre is cheaper
    assert np.allclose(sol.x, [2.0, 0.5], atol=1e-9) and sol.slack[2] == pytest.approx(0.5, rel=1e-9)
    bounded = lp.solve(rows, G, cost, np.array([0.0, 1.0]), np.array([1.5, 10.0]))
    assert np.allclose(bounded.x, [1.5, 1.0]) and bounded.slack[0] == pytest.approx(0.5, rel=1e-9)
    smooth = lp.solve(rows, G, cost, np.zeros(2), np.full(2, 10.0), pairs=[(0, 1)])
    assert smooth.objective_m3 == pytest.approx(3.5e-3 + lp.SMOOTH_COST * 2e-3 * 1.5 + 0.0, rel=1e-6)
