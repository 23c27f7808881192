"""`shotsim calibrate`: fit the spray parameters to a measured layer (sweeps.calibrate, docs/calibrate.md).

    shotsim calibrate --measured DIR --run RUN_DIR --out DIR [--model FILE] [--folds N] [--no-validate]
                      [--method gauss-newton|lbfgs]

--measured: a `shotsim measure` output measured on the run's mesh (`--mesh RUN_DIR/mesh.ply`); --run: a
`shotsim simulate ... --executed LOG` output (the executed run's steps come from its log); --model: the prior
(default the built-in parameters).

Outputs in DIR: model.json (read by every command's `--model FILE`; its `calibration` holds the fit's values,
standard errors, correlations, the parameters held and why, and the validation) and calibration.json (the same
report with the loss trace) last.
"""
from __future__ import annotations

from shotsim_cli import output
from shotsim_cli.args import check_out_dir, positive_int
from shotsim_cli.model_flags import add_model_argument, model_from_args


def add_arguments(p) -> None:
    p.add_argument("--measured", required=True, metavar="DIR", help="the measured layer (shotsim measure's DIR, "
                   "measured on the run's mesh)")
    p.add_argument("--run", required=True, metavar="RUN_DIR", help="the executed run (shotsim simulate --executed "
                   "LOG's DIR)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    add_model_argument(p, "the prior")
    p.add_argument("--folds", type=positive_int, default=2, metavar="N",
                   help="hold-out validation: fit on N-1 chainage bands, predict the one left out (default: %(default)s)")
    p.add_argument("--no-validate", action="store_true", help="skip the hold-out validation")
    p.add_argument("--method", choices=("gauss-newton", "lbfgs"), default="gauss-newton",
                   help="the optimiser: Levenberg-Marquardt on the Jacobian, or optax L-BFGS (default: %(default)s)")
    output.add_json_argument(p, "calibration.json")
    output.add_quiet_argument(p, "the parameter line")


def _lines(doc: dict) -> list[str]:
    fit = doc["fit"]
    out = ["calibrated " + ", ".join(
        f"{k} {v:.4g}" + (f" ± {fit['se'][k]:.2g}" if k in fit["se"] else " (held)") for k, v in fit["values"].items())]
    for k, why in fit["held"].items():
        out.append(f"held     {k} at its prior: {why}")
    out.append(f"fit      {fit['n_faces']:,} measured faces, reduced chi² {fit['chi2_reduced']:.3f}, "
               f"{fit['iterations']} iterations; per m²: fitted p95 {_mm(doc['in_sample']['fitted'])} mm, "
               f"prior p95 {_mm(doc['in_sample']['prior'])} mm")
    for f in (doc.get("validation") or {}).get("folds", []):
        out.append(f"hold-out y {f['y_m'][0]:.2f}..{f['y_m'][1]:.2f} m: per-m² p95 fitted {_mm(f['fitted'])} mm, "
                   f"prior {_mm(f['prior'])} mm ({f['fitted']['cells']} cells)")
    return out


def _mm(e: dict) -> str:
    return "-" if e.get("p95_mm") is None else f"{e['p95_mm']:.1f}"


def run(args) -> int:
    from sweeps.calibrate import calibrate_dir

    model, prior = model_from_args(args)
    check_out_dir(args.out)
    doc = calibrate_dir(args.run, args.measured, args.out, model=model, prior=prior, method=args.method,
                        folds=None if args.no_validate else args.folds, say=output.say_for(args)).doc
    if args.json:
        output.emit_json(doc)
        return 0
    lines = _lines(doc)
    print(lines[0] if args.quiet else "\n".join(lines))
    if not args.quiet:
        print(f"outputs  {args.out}: model.json, calibration.json ({doc['calibrate_s']:.1f} s)")
    return 0
