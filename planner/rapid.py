"""The plan as ABB RAPID (Shotcrete.mod), written in the frames and names an ABB controller reads (docs/rapid.md).
Input: the plan.json object (planner.export.plan_dict) and the planner.robot.Robot whose URDF it was planned on.

Frames (docs/rapid.md "Frames"). A tooldata's tframe is given in the controller's `tool0` frame (origin at the
flange, z out of the flange). The URDF's `flange` (link_6) has x out of the flange and its `tool0` link is
flange * Ry(pi/2); both come from the URDF through Pinocchio (`flange_T_tool0`), never hard-coded. So
tframe = inv(flange_T_tool0) . flange_T_tcp (`tool0_T_tcp`), in mm with the quaternion [w, x, y, z], and the
load's centre of gravity is in the same frame. A robtarget is the TCP pose in the work object used (wobj0 = the
robot base of the target's section); the controller places tool0 so that tool0 . tframe = robtarget.

Names (docs/rapid.md "Names"). Every data name is derived from the exact value it holds, so two declarations
never share a name: `vSpray438` holds 438 mm/s, `vJoint250` 250 mm/s, `zSpray50` 50 mm; targets are named by
their index in plan.json (`j<section>_<i>`, `p<section>_<i>`). Speeds are quantised to SPEED_QUANTUM_MMPS
(docs/rapid.md measures what that changes). A joint move names ABB's predefined speeddata where its speed is
one of them (v500 for the 0.5 m/s approach), else a declared `vJoint<mm/s>`.

Layout (docs/rapid.md "Size"): one module with PROC main when the plan has at most MAX_MODULE_TARGETS targets;
otherwise a main module (tool, speeds, zones, pump sync, PROC main) and one module per section
(`<name>S<k>.mod`: its targets and PROC Section<k>), which main loads from RAPID_DIR, runs by late binding and
unloads in turn, so that only one section's targets are in program memory at a time.

Pump sync (plan.json `speed_schedule.pump_sync`, off_speed_factor f != 1; docs/planner.md "Pump sync"): the
module takes the pump's stroke signal (digital input PUMP_STROKE_SIGNAL, a rising edge at each flow start) as
an interrupt and applies the speed factor with the controller's speed override, so the modulation stays locked
to the real pump however its period drifts:

    CONNECT intStroke WITH trStroke;  ISignalDI diPumpStroke, 1, intStroke;
    TRAP trStroke: period := ClkRead (the time since the last stroke, once one is measured); SpeedRefresh on;
                   ITimer \\Single, duty * period, intGap  (the flow's end, one-shot)
    TRAP trGap:    SpeedRefresh off
    IDelete intStroke / intGap at the end.

SpeedRefresh takes an override of 0..100 % only, so the programmed linear speeds are scaled by m = max(1, f)
and the overrides are on = 100 / m, off = 100 f / m. The instructions and their arguments are those of ABB's
"Technical reference manual - RAPID Instructions, Functions and Data types" (3HAC050917-001): CONNECT,
ISignalDI (signal, edge 1 = rising, intnum), ITimer \\Single (time s, intnum), IDelete, SpeedRefresh (Override
num, %), ClkReset / ClkStart / ClkRead (clock, s), Load \\Dynamic / UnLoad (FilePath, \\File), late binding
%"routine"%. robot_link.pump emulates this module's logic (robot_link.emulator).

Flow follows speed (plan.json `flow.follows_speed`; docs/rapid.md "Flow follows speed"): the spraying moves are
TriggL moves whose trigger is a TriggSpeed event, ABB's dispensing idiom. The controller then drives the analog
output FLOW_SIGNAL (the pump's stroke-rate set-point, % of its nominal rate) with the logical value
ScaleValue x the actual TCP speed (mm/s), written ScaleLag s before the TCP gets there (the pump's lag) and, at a
deceleration, DipLag s before it. ScaleValue = 100 / v_tcp of the move, so the pump runs at 100 % at the
programmed speed and slows with the robot wherever its limits hold it back:

    TriggSpeed tFlow, 0 \\Start, nPumpLag, aoPumpRate, 100 / 438 \\DipLag:=nPumpDipLag;   (first move of a stretch)
    TriggL p0_00001, vSpray438, tFlow, zSpray50, tNozzle;
    TriggSpeed tFlow, 0 \\Start, nPumpLag, aoPumpRate, 100 / 437;                          (where the speed changes)
    ...
    TriggSpeed tFlowEnd, 0, nPumpLag, aoPumpRate, 0;                                         (the stretch's last move:
    TriggL p0_00120, vSpray438, tFlow \\T2:=tFlowEnd, zSpray50, tNozzle;                      0 at its end point)

TriggSpeed (TriggData, Distance [\\Start], ScaleLag, AO, ScaleValue [\\DipLag] [\\ErrDO] [\\Inhib]) and TriggL
(ToPoint, Speed, Trigg1 [\\T2 ...], Zone, Tool) as in ABB's RAPID reference; \\DipLag is given on the first
TriggSpeed of a sequence (the controller keeps it for the rest). robot_link.emulator emulates the pump's response
(shotsim.flow_follow).
"""
from __future__ import annotations

import numpy as np

PUMP_SIGNAL = "doShotcretePump"
PUMP_STROKE_SIGNAL = "diPumpStroke"       # digital input: the pump's stroke (rising edge = the flow starts)
FLOW_SIGNAL = "aoPumpRate"                # analog output: the pump's stroke-rate set-point, % of its nominal rate
TOOL_MASS_KG = 25.0
COG_FRACTION = 0.25                       # load's centre of gravity: this fraction of the way flange -> TCP
SPEED_QUANTUM_MMPS = 1.0                  # speeddata v_tcp resolution written (docs/rapid.md "Names")
ZONE_QUANTUM_MM = 1.0
# ABB's predefined speeddata vN := [N, 500, 5000, 1000] (RAPID reference, speeddata), N mm/s
PREDEFINED_SPEEDS_MMPS = (5, 10, 20, 30, 40, 50, 60, 80, 100, 150, 200, 300, 400, 500, 600, 800, 1000, 1500,
                          2000, 2500, 3000, 4000, 5000, 6000, 7000)
SPEED_REST = "500, 5000, 1000"            # v_ori deg/s, v_leax mm/s, v_reax deg/s: those of the predefined data
MAX_MODULE_TARGETS = 5000                 # above this many targets: one module per section (docs/rapid.md "Size")
RAPID_DIR = "HOME:/Shotcrete"             # controller folder the section modules are loaded from
INDENT = "  "                             # the indentation rapidchecker's grammar expects


# ------------------------------------------------------------------------------------------ frames
def flange_T_tool0(robot) -> np.ndarray:
    """(4, 4): the URDF `tool0` frame (ABB's tool0) in the URDF `flange` frame, from the robot's Pinocchio model
    (both frames are placed on joint 6)."""
    m = robot.model
    fl, t0 = (m.frames[m.getFrameId(n)] for n in ("flange", "tool0"))
    if fl.parentJoint != t0.parentJoint:
        raise ValueError(f"{robot.name}: the URDF's flange and tool0 hang on different joints")
    return np.asarray(fl.placement.inverse().homogeneous @ t0.placement.homogeneous, dtype=np.float64)


def tool0_T_tcp(robot, flange_T_tcp) -> np.ndarray:
    """(4, 4) m: the TCP in ABB's tool0 frame, the tframe of the tooldata: inv(flange_T_tool0) . flange_T_tcp."""
    return np.linalg.solve(flange_T_tool0(robot), np.asarray(flange_T_tcp, dtype=np.float64))


def quat_wxyz(R) -> np.ndarray:
    """ABB orientation [q1, q2, q3, q4] = [w, x, y, z] of rotation matrices (..., 3, 3), w >= 0 -> (..., 4)."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, float)
    xyzw = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    q = xyzw[:, [3, 0, 1, 2]]
    q[q[:, 0] < 0] *= -1
    return q.reshape(R.shape[:-2] + (4,))


def confdata(robot, q) -> np.ndarray:
    """ABB confdata [cf1, cf4, cf6, cfx] of joint vectors q (..., 6) rad -> (..., 4) int: quadrants
    floor(q / 90 deg) of axes 1, 4, 6; cfx = 4 (wrist centre behind axis 1) + 2 (behind the lower arm, the
    axis 2 -> 3 line, in the arm plane) + (axis 5 < 0)."""
    q = np.asarray(q, float)
    F = robot.base_T_links(q)                     # (..., 8, 4, 4): base, link_1..link_6, flange
    p2, p3, fl = F[..., 2, :3, 3], F[..., 3, :3, 3], F[..., 7, :, :]
    C = fl[..., :3, 3] - robot.opw.c4 * fl[..., :3, 0]
    f = np.stack([np.cos(q[..., 0]), np.sin(q[..., 0]), np.zeros(q.shape[:-1])], -1)
    a, w = p3 - p2, C - p2
    dot = lambda u, v: np.sum(u * v, axis=-1)
    behind_arm = dot(a, f) * w[..., 2] - a[..., 2] * dot(w, f) > 0
    behind_ax1 = dot(C, f) < 0
    cf = np.floor(q[..., [0, 3, 5]] / (np.pi / 2) + 1e-12).astype(int)
    cfx = 4 * behind_ax1.astype(int) + 2 * behind_arm.astype(int) + (q[..., 4] < 0).astype(int)
    return np.concatenate([cf, cfx[..., None]], axis=-1)


# ------------------------------------------------------------------------------------------ values and names
def _num(v, p=3) -> str:
    s = f"{v:.{p}f}".rstrip("0").rstrip(".") if p else f"{v:.0f}"
    return "0" if s in ("-0", "") else s


def _list(vs, p=3) -> str:
    return ", ".join(_num(v, p) for v in vs)


def quantised(v, quantum: float) -> float:
    """v rounded to a multiple of quantum (the value the module writes)."""
    return float(np.round(float(v) / quantum) * quantum)


def value_name(prefix: str, v: float) -> str:
    """A RAPID name that holds value v exactly: prefix + v's digits, 'p' for the decimal point (vSpray437p5)."""
    return prefix + _num(v, 6).replace(".", "p").replace("-", "m")


def pump_sync(plan: dict) -> dict | None:
    """The pump-sync settings of a plan.json object, or None without pump sync: period_s (nominal, used until
    one stroke period is measured), duty, f (off_speed_factor), scale m = max(1, f) of the programmed speeds,
    on_pct = 100 / m and off_pct = 100 f / m (the speed overrides while the pump flows / in its gaps)."""
    sc = plan.get("speed_schedule") or {}
    if not sc.get("pump_sync"):
        return None
    f = float(sc["off_speed_factor"])
    m = max(1.0, f)
    return {"period_s": float(sc["pump"]["period_s"]), "duty": float(sc["pump"]["duty"]), "f": f, "scale": m,
            "on_pct": 100.0 / m, "off_pct": 100.0 * f / m}


def flow_follow(plan: dict) -> dict | None:
    """The flow-follows-speed settings of a plan.json object (its `flow` when follows_speed: scale_lag_s,
    dip_lag_s, ...), or None."""
    f = plan.get("flow") or {}
    return f if f.get("follows_speed") else None


def move_data(plan: dict) -> list[dict]:
    """Per target of plan.json: the data its move names. Keys: name (the target's), kind "MoveAbsJ" | "MoveL" |
    "TriggL" (a spraying move when the flow follows the speed), speed (speeddata name), v_mmps (its programmed
    v_tcp: the plan's speed, times max(1, f) on linear moves with pump sync, quantised), predefined (speed is
    ABB's own vN), zone (zonedata name: fine for joint moves), zone_mm, pump (0/1 during it)."""
    sync = pump_sync(plan)
    trigg = flow_follow(plan) is not None
    m = sync["scale"] if sync else 1.0
    out = []
    for i, t in enumerate(plan["targets"]):
        joint = t["motion"] == "joint"
        v = quantised(t["speed_mps"] * 1e3 * (1.0 if joint else m), SPEED_QUANTUM_MMPS)
        predefined = joint and v in PREDEFINED_SPEEDS_MMPS
        if joint:
            speed = f"v{v:.0f}" if predefined else value_name("vJoint", v)
            zone, z = "fine", 0.0
        else:
            speed = value_name("vSpray", v)
            z = quantised(t["zone_m"] * 1e3, ZONE_QUANTUM_MM)
            zone = value_name("zSpray", z)
        pump = int(bool(t.get("spray", not joint)) and not joint)
        kind = "MoveAbsJ" if joint else "TriggL" if trigg and pump else "MoveL"
        out.append({"name": f"{'j' if joint else 'p'}{t['section']}_{i:05d}", "kind": kind,
                    "speed": speed, "v_mmps": v, "predefined": predefined, "zone": zone, "zone_mm": z,
                    "pump": pump})
    return out


# ------------------------------------------------------------------------------------------ modules
def rapid_modules(plan: dict, robot, *, name: str = "Shotcrete",
                  max_targets: int = MAX_MODULE_TARGETS) -> dict[str, str]:
    """The RAPID files of a plan: {file name: text}. One module `<name>.mod` with every target when the plan
    has at most max_targets targets; else `<name>.mod` (data and PROC main, which loads the rest in turn) and
    one `<name>S<k>.mod` per section k with its targets and PROC Section<k>."""
    md = move_data(plan)
    sync = pump_sync(plan)
    head = _header(plan, robot, md, sync, split=len(md) > max_targets, name=name)
    secs = [s["index"] for s in plan["sections"]]
    rows = {k: [i for i, t in enumerate(plan["targets"]) if t["section"] == k] for k in secs}
    if len(md) <= max_targets:
        body, main = _target_lines(plan, robot, md, list(range(len(md)))), []
        for k in secs:
            main += _section_intro(plan, k) + _moves(md, rows[k], sync)
        text = _module(name, head + body + (_sync_traps() if sync else []) + _main(main, sync))
        return {f"{name}.mod": text}
    files, main = {}, []
    for k in secs:
        mod = f"{name}S{k}"
        sec_body = _target_lines(plan, robot, md, rows[k]) + ["", f"PROC Section{k}()"] \
            + [INDENT + ln for ln in _moves(md, rows[k], sync)] + ["ENDPROC"]
        files[f"{mod}.mod"] = _module(mod, [f"! {plan['robot']} section {k}: {len(rows[k])} targets, loaded and "
                                            f"run by {name}.mod"] + sec_body)
        main += _section_intro(plan, k) + [f"Load \\Dynamic, sModDir \\File:=\"{mod}.mod\";", f"%\"Section{k}\"%;",
                                           f"UnLoad sModDir \\File:=\"{mod}.mod\";"]
    files = {f"{name}.mod": _module(name, head + (_sync_traps() if sync else []) + _main(main, sync)), **files}
    return files


def rapid_module(plan: dict, robot, *, name: str = "Shotcrete") -> str:
    """The single-module text of a plan (every target in one module, whatever its size)."""
    return rapid_modules(plan, robot, name=name, max_targets=len(plan["targets"]))[f"{name}.mod"]


def _module(name: str, lines: list[str]) -> str:
    """MODULE name ... ENDMODULE with lines indented one level (empty lines stay empty), newline at the end."""
    return "\n".join([f"MODULE {name}"] + [INDENT + ln if ln else "" for ln in lines] + ["ENDMODULE", ""])


def _header(plan: dict, robot, md: list[dict], sync: dict | None, *, split: bool, name: str) -> list[str]:
    """Comments, tooldata tNozzle (tool0 frame), the speeddata and zonedata the moves name, the pump-sync data
    and, when split, the folder the section modules are loaded from."""
    T = tool0_T_tcp(robot, plan["tool"])
    cog = np.linalg.solve(flange_T_tool0(robot), np.r_[COG_FRACTION * np.asarray(plan["tool"])[:3, 3], 1.0])[:3]
    xyz = lambda p: ", ".join(_num(v * 1e3) for v in p)
    L = [f"! Generated by shotsim plan: robot {plan['robot']}, {len(plan['targets'])} targets in "
         f"{len(plan['sections'])} section(s); frames and names: docs/rapid.md.",
         f"! Joint moves (MoveAbsJ) run with the pump off, linear moves (MoveL, TriggL) with it on ({PUMP_SIGNAL})",
         "! where the plan sprays. robtargets: the TCP in the robot base of their section (wobj0), mm and quaternions.",
         "! tNozzle: the TCP in tool0 (z out of the flange), load centre of gravity in tool0 too.",
         "! ConfL \\Off: linear moves keep the configuration of the joint move before them (the planner",
         "! guarantees one continuous IK branch per linear stretch); confdata are given for reference.",
         f"PERS tooldata tNozzle := [TRUE, [[{xyz(T[:3, 3])}], [{_list(quat_wxyz(T[:3, :3]), 8)}]], "
         f"[{_num(TOOL_MASS_KG, 1)}, [{xyz(cog)}], [1, 0, 0, 0], 0, 0, 0]];"]
    speeds = sorted({(d["speed"], d["v_mmps"]) for d in md if not d["predefined"]}, key=lambda s: (s[0][:6], s[1]))
    L += [f"CONST speeddata {n} := [{_num(v, 6)}, {SPEED_REST}];" for n, v in speeds]
    for n, z in sorted({(d["zone"], d["zone_mm"]) for d in md if d["zone"] != "fine"}, key=lambda s: s[1]):
        L.append(f"CONST zonedata {n} := [FALSE, {_num(z)}, {_num(1.5 * z)}, {_num(1.5 * z)}, {_num(0.15 * z)}, "
                 f"{_num(1.5 * z)}, {_num(0.15 * z)}];")
    if split:
        mods = [f"{name}S{s['index']}.mod" for s in plan["sections"]]
        L += [f"! PROC main loads {mods[0]} ... {mods[-1]} from {RAPID_DIR} in turn: copy them there.",
              f"CONST string sModDir := \"{RAPID_DIR}\";"]
    flow = flow_follow(plan)
    nominal = (plan.get("params") or {}).get("flow_high")
    if nominal is not None:     # what the crew sets the pump to (a touch-up turns it down for shallow deficits)
        L.append(f"! The pump's nominal rate: {float(nominal):.2f} L/s (plan.json params.flow_high).")
    return L + (_sync_decl(sync) if sync else []) + (_flow_decl(flow) if flow else [])


def _flow_decl(flow: dict) -> list[str]:
    return [f"! Flow follows speed: {FLOW_SIGNAL} (the pump's stroke-rate set-point, % of its nominal rate) is",
            "! 100 / v_tcp x the actual TCP speed on every spraying move (TriggSpeed with TriggL), written nPumpLag s",
            "! ahead of the TCP and nPumpDipLag s before a deceleration; 0 at the end of each spray stretch.",
            f"CONST num nPumpLag := {float(flow['scale_lag_s']):.3f};",
            f"CONST num nPumpDipLag := {float(flow['dip_lag_s']):.3f};",
            "VAR triggdata tFlow;",
            "VAR triggdata tFlowEnd;"]


def _sync_decl(sync: dict) -> list[str]:
    return ["! Pump sync: the speed follows the pump's strokes (rising edges of "
            f"{PUMP_STROKE_SIGNAL}, the flow starts);",
            f"! the programmed speeds are scaled by {sync['scale']:g} = max(1, off_speed_factor "
            f"{sync['f']:g}), SpeedRefresh lowers them.",
            f"CONST num nPumpDuty := {sync['duty']:.6f};",
            f"CONST num nPumpPeriodNom := {sync['period_s']:.6f};",
            f"CONST num nOvrOn := {sync['on_pct']:.4f};",
            f"CONST num nOvrOff := {sync['off_pct']:.4f};",
            f"VAR num nPumpPeriod := {sync['period_s']:.6f};",
            "VAR num nStrokes := 0;",
            "VAR clock clkStroke;",
            "VAR intnum intStroke;",
            "VAR intnum intGap;"]


def _sync_traps() -> list[str]:
    """trStroke (at each stroke: measure the period, the on override, arm the gap timer) and trGap."""
    body = ["! a stroke: the flow starts. The period is the time since the previous stroke (nominal until",
            "! one is measured); the flow ends duty x period after this stroke: a one-shot timer",
            "IF nStrokes > 0 nPumpPeriod := ClkRead(clkStroke);",
            "ClkReset clkStroke;",
            "ClkStart clkStroke;",
            "nStrokes := nStrokes + 1;",
            "SpeedRefresh nOvrOn;",
            "IDelete intGap;",
            "CONNECT intGap WITH trGap;",
            "ITimer \\Single, nPumpDuty * nPumpPeriod, intGap;"]
    return (["", "TRAP trStroke"] + [INDENT + s for s in body] + ["ENDTRAP", "", "TRAP trGap",
            INDENT + "! the pump's gap: the off override until the next stroke", INDENT + "SpeedRefresh nOvrOff;",
            "ENDTRAP"])


def _target_lines(plan: dict, robot, md: list[dict], rows: list[int]) -> list[str]:
    """The CONST jointtarget / robtarget lines of the targets at indices rows of plan.json."""
    if not rows:
        return []
    tg = [plan["targets"][i] for i in rows]
    bases = {s["index"]: np.asarray(s["base_pose"]) for s in plan["sections"]}
    P = np.linalg.solve(np.stack([bases[t["section"]] for t in tg]), np.array([t["pose"] for t in tg]))
    quats = quat_wxyz(P[:, :3, :3])
    cfs = confdata(robot, np.array([t["joints"] for t in tg]))
    L = []
    for j, (i, t) in enumerate(zip(rows, tg)):
        if md[i]["kind"] == "MoveAbsJ":
            L.append(f"CONST jointtarget {md[i]['name']} := [[{_list(np.degrees(t['joints']), 4)}], "
                     "[9E9, 9E9, 9E9, 9E9, 9E9, 9E9]];")
        else:
            L.append(f"CONST robtarget {md[i]['name']} := [[{_list(P[j, :3, 3] * 1e3)}], "
                     f"[{_list(quats[j], 8)}], [{', '.join(map(str, cfs[j]))}], "
                     "[9E9, 9E9, 9E9, 9E9, 9E9, 9E9]];")
    return L


def _section_intro(plan: dict, k: int) -> list[str]:
    """The comment before section k's moves, and the operator stop for the car move before a further section."""
    sc = next(s for s in plan["sections"] if s["index"] == k)
    y0 = f" (section y0 = {sc['y0']:.3f} m)" if "y0" in sc else ""
    L = [f"! section {k}: car at y = {sc['car_y']:.3f} m{y0}"]
    if k != plan["sections"][0]["index"]:
        L += [f"TPWrite \"Move the car to y = {sc['car_y']:.3f} m for section {k}, then PLAY\";", "Stop;"]
    return L


def _moves(md: list[dict], rows: list[int], sync: dict | None) -> list[str]:
    """The moves of the targets at indices rows, the pump switched on before a move that sprays and off (at the
    previous target: WaitRob \\InPos) before one that does not; off again after the last. With pump sync every
    pump start begins with the on override and a fresh period measurement (a restarted pump's first stroke).
    TriggL moves get their TriggSpeed events (module doc, "Flow follows speed")."""
    L, pump, scale = [], 0, None
    for j, i in enumerate(rows):
        d = md[i]
        if d["pump"] != pump:
            if d["pump"]:
                L += (["nStrokes := 0;", "SpeedRefresh nOvrOn;"] if sync else []) + [f"SetDO {PUMP_SIGNAL}, 1;"]
            else:
                L += ["WaitRob \\InPos;", f"SetDO {PUMP_SIGNAL}, 0;"]
            pump, scale = d["pump"], None
        if d["kind"] != "TriggL":
            L.append(f"{d['kind']} {d['name']}, {d['speed']}, {d['zone']}, tNozzle;")
            continue
        if d["v_mmps"] != scale:
            L.append(f"TriggSpeed tFlow, 0 \\Start, nPumpLag, {FLOW_SIGNAL}, 100 / {_num(d['v_mmps'], 6)}"
                     + (" \\DipLag:=nPumpDipLag;" if scale is None else ";"))
            scale = d["v_mmps"]
        last = j + 1 == len(rows) or md[rows[j + 1]]["pump"] != d["pump"]
        if last:
            L.append(f"TriggSpeed tFlowEnd, 0, nPumpLag, {FLOW_SIGNAL}, 0;")
        trig = "tFlow \\T2:=tFlowEnd" if last else "tFlow"
        L.append(f"TriggL {d['name']}, {d['speed']}, {trig}, {d['zone']}, tNozzle;")
    if pump:
        L += ["WaitRob \\InPos;", f"SetDO {PUMP_SIGNAL}, 0;"]
    return L


def _main(body: list[str], sync: dict | None) -> list[str]:
    """PROC main around body: configuration monitoring, the pump off, and with sync the stroke interrupt
    connected first and deleted at the end."""
    L = ["", "PROC main()", "ConfJ \\On;", "ConfL \\Off;", f"SetDO {PUMP_SIGNAL}, 0;"]
    if sync:
        L += ["IDelete intStroke;", "CONNECT intStroke WITH trStroke;",
              f"ISignalDI {PUMP_STROKE_SIGNAL}, 1, intStroke;"]
    L += body
    if sync:
        L += ["IDelete intStroke;", "IDelete intGap;", "SpeedRefresh 100;"]
    return L[:2] + [INDENT + ln for ln in L[2:]] + ["ENDPROC"]
