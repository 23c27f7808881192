"""The opening section of a run's report (the demo's): what the robot runs. The final choice after the schedule
step (the scheduled set when it replaced the constant one, else the constant set), its parameters and speed
schedule, and the run's planned and executed layer side by side; then, when the run went on to the site's loop
(`summary["loop"]`: scan, measure, calibrate, touch up), one row per stage with its numbers.

`answer_section(summary) -> (title, html)` goes first on the page (results.report.build_report's `lead`).
summary: the demo's summary.json dict (results.executable.run_summary plus its `schedule` block and, optionally,
`loop`, `ledger`). The loop's part: its stages, the per-m² errors between the layers, the spray parameters
(default, stand-in, fitted) and the concrete ledger of both passes (results.report.ledger_html).
"""
from __future__ import annotations

from results.report import _num, esc, ledger_html

ANSWER_TITLE = "The answer: what the robot runs"
_SIDE_ROWS = (("lining mean cm", "lining", "mean_cm", 2), ("lining nstd", "lining", "nstd", 3),
              ("lining coverage", "lining", "coverage", 3), ("lining max cm", "lining", "max_cm", 2),
              ("advance m/min", "lining", "advance_m_per_min", 3), ("run max / lining mean", "lumps", "max_ratio", 2),
              ("spray time s", None, "projection_time_s", 0))


def _params_line(chosen: dict, sc: dict) -> str:
    """The set as the robot runs it: path, speed, radius, frequency, increment, the knots and off-speed factor
    of a scheduled set, pump sync."""
    knots = chosen.get("speed_knots") or ()
    sched = (f"; speed knots [{', '.join(f'{k:.3f}' for k in knots)}], off-speed factor "
             f"{_num(chosen.get('off_speed_factor', 1.0), 3)}" if knots else "; constant speed")
    return (f"<b>{esc(chosen.get('path'))}</b>, v {_num(chosen.get('speed'), 3)} m/s, r {_num(chosen.get('radius'), 3)} "
            f"m, λ {_num(chosen.get('frequency'), 2)} /m, Δy {_num(chosen.get('increment_m'), 3)} m{esc(sched)}"
            f"{'; pump sync' if sc.get('pump_sync') else ''} (run_id {esc(chosen.get('run_id'))})")


def side_table(summary: dict) -> str:
    """The run's planned and executed side by side (run_summary's `planned` and `executed`)."""
    p, e = summary["planned"], summary["executed"]

    def val(side, key, k):
        return side.get(k) if key is None else (side.get(key) or {}).get(k)

    cells = "".join(f"<tr><td>{esc(n)}</td><td>{_num(val(p, key, k), d)}</td><td>{_num(val(e, key, k), d)}</td></tr>"
                    for n, key, k, d in _SIDE_ROWS)
    return f"<table><tr><th>the run</th><th>planned</th><th>executed</th></tr>{cells}</table>"


def loop_table(stages: list) -> str:
    """One row per stage of the site's loop: stages [{stage, mean_cm, min_cm (per m²), p5_cm, passes (bool or
    None), concrete_m3_per_m, note}] in the order they ran."""
    head = ("<tr><th>stage</th><th>mean cm</th><th>min cm (per m²)</th><th>p5 cm</th><th>requirement</th>"
            "<th>pumped m³/m</th><th class=\"l\">note</th></tr>")
    rows = []
    for s in stages:
        ok = s.get("passes")
        verdict = "–" if ok is None else ("pass" if ok else "FAIL")
        rows.append(f"<tr><td class=\"l\">{esc(s['stage'])}</td><td>{_num(s.get('mean_cm'), 2)}</td>"
                    f"<td>{_num(s.get('min_cm'), 2)}</td><td>{_num(s.get('p5_cm'), 2)}</td><td>{verdict}</td>"
                    f"<td>{_num(s.get('concrete_m3_per_m'), 3)}</td><td class=\"l\">{esc(s.get('note', ''))}</td></tr>")
    return f"<table>{head}{''.join(rows)}</table>"


def answer_section(summary: dict) -> tuple[str, str]:
    """(title, html) of the page's first section: the final set, why it is the one, planned against executed,
    and the loop's stages when summary has them."""
    sc = summary.get("schedule") or {}
    chosen = summary["chosen"]
    which = sc.get("set", "constant")
    out = [f"<p>The robot runs the <b>{esc(which)}</b> set: {_params_line(chosen, sc)}.</p>"]
    if sc.get("why"):
        out.append(f"<p class=\"note\">{esc(sc['why'])}</p>")
    run = summary.get("run") or {}
    out.append(f"<p>{esc(run.get('sections', '?'))} sections at Δy {_num(run.get('increment_m'), 2)} m; planned: "
               "the plan's simulation; executed: the plan run on the robot emulator and the deposit re-simulated "
               "from its log.</p>")
    out.append(side_table(summary))
    loop = summary.get("loop") or {}
    if loop.get("stages"):
        out.append(f"<h3>The site's loop ({esc(loop.get('requirement', ''))})</h3>")
        if loop.get("stand_in"):
            out.append(f"<p class=\"note\">{esc(loop['stand_in'])}</p>")
        out.append(loop_table(loop["stages"]))
        if loop.get("errors"):
            out.append(errors_line(loop["errors"]))
        if loop.get("params"):
            out.append(params_table(loop["params"]))
        if loop.get("ledger"):
            out.append("<h3>The concrete ledger of both passes</h3>" + ledger_html(loop["ledger"]))
    return ANSWER_TITLE, "\n".join(out)


_ERRORS = (("measured_vs_tunnel", "measured against the tunnel's layer"),
           ("default_vs_measured", "default model against the measured layer"),
           ("calibrated_vs_measured", "fitted model against the measured layer"))


def errors_line(errors: dict) -> str:
    """The loop's per-m² errors (sweeps.calibrate.cell_errors records: p95 and mean in mm) as one note."""
    parts = [f"{label}: p95 {_num((errors.get(k) or {}).get('p95_mm'), 1)} mm, mean "
             f"{_num((errors.get(k) or {}).get('mean_mm'), 1)} mm" for k, label in _ERRORS if k in errors]
    return f"<p class=\"note\">Per m² of the judged band: {esc('; '.join(parts))}.</p>"


def params_table(params: dict) -> str:
    """The spray parameters: the defaults, the stand-in's and the fitted ones (with their standard errors; held
    ones marked), one row each."""
    fitted, se, held = params.get("fitted") or {}, params.get("se") or {}, params.get("held") or {}
    rows = "".join(f"<tr><td>{esc(k)}</td><td>{_num((params.get('default') or {}).get(k), 3)}</td>"
                   f"<td>{_num((params.get('stand_in') or {}).get(k), 3)}</td><td>{_num(v, 3)}"
                   + (f" ± {se[k]:.2g}" if k in se else " (held)" if k in held else "") + "</td></tr>"
                   for k, v in fitted.items())
    return ("<table><tr><th>spray parameter</th><th>default</th><th>stand-in tunnel</th><th>fitted</th></tr>"
            f"{rows}</table>")
