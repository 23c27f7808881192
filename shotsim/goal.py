"""The goal of a choice or of an optimisation, as ONE object (stdlib only, so that the command line can build it
without loading jax; numpy is imported where arrays are evaluated): a set of rules on the layer's metrics, the
metric minimised among the sets that meet them, the part of the layer everything is read for, and optionally a
design line that gives every face its own target thickness. Users give it in cm; `Goal.objective_terms`
converts it once for the differentiable objective (shotsim.objective.ObjectiveSpec.of, m).

A rule is `metric op value` on a thickness metric (mean_cm, std_cm, min_cm, max_cm, a percentile pN_cm; cm), a
ratio (nstd, coverage) or a target-relative metric of the design line (below_target: the area share of the
faces thinner than their target; missing_m3: the concrete missing below the targets, m³): `mean_cm within
5 ± 0.5`, `coverage >= 0.9`, `mean_cm >= 6`, `p5_cm >= 4`, `below_target <= 0.05`. Where a rule is judged
(`Rule.column` names the statistic that is compared):
- "part": the statistic of the part's layer over its faces (area-weighted);
- "face": every face holds the bound (a thickness rule only: `>=` reads the part's min_cm, `<=` its max_cm);
- "m2": the statistic of the layer averaged over 1 m² cells of the unrolled wall (`m2_` + metric: the
  thinnest m² for min_cm), as scanner systems report a noisy measured layer (docs/measure.md).

Presets (`Goal.preset`): `report`, the report's example and the default (mean 5 ± 0.5 cm, coverage ≥ 0.9,
least nstd, of the lining), and `bane-nor` (mean ≥ 60 mm, measured minimum ≥ 40 mm judged per m²; least mean
thickness, i.e. least concrete, until a concrete-per-metre metric exists).

Parts (`PARTS`): "lining" (the steady-state lining of a run of sections at each set's chosen increment,
docs/lining.md), or one section's centred "1/3", "2/3" or whole "3/3".

The judged faces (`judged_wall`, one definition for every layer a requirement judges: predicted, executed,
measured, and the objectives that aim at it): the wall above the floor band, i.e. the faces whose centroid is
more than FLOOR_BAND_M above the floor top. The band below is the footing, which the paths do not spray (their
lowest nozzle, z_start, is 0.5 m by default: SPEC §14's "floor band, below the lowest nozzle"); a minimum over
it could never be met by any speed. The §6 metrics (mean, nstd, coverage) keep their own faces (all above
ground + GROUND_TOL_M). docs/measure.md "Which faces are judged".

The design line (`DesignLine`): the theoretical excavation line, a standard profile of `shotsim tunnel`, a
polyline file or a mesh, with a design thickness D. Per face the target is max(t_min, overbreak + D)
(`Goal.face_target_cm`; t_min the goal's `min_cm >=` bound, 0 without one), the overbreak measured along the
normal from the design line to the rock (planner.design_line.overbreak_m; negative: underbreak).
"""
from __future__ import annotations

import dataclasses
import math
import re

from shotsim.errors import InputError

LINING = "lining"
PARTS = (LINING, "1/3", "2/3", "3/3")
OPS = (">=", "<=", "within")
JUDGED = ("part", "face", "m2")
MEAN, COVERAGE, MIN = "mean_cm", "coverage", "min_cm"
BELOW_TARGET, MISSING = "below_target", "missing_m3"
TARGET_METRICS = (BELOW_TARGET, MISSING)      # rules that need a design line (a per-face target)
FLOOR_BAND_M = 0.5       # faces up to this far above the floor top are not judged (the footing band; docstring)


def judged_wall(z_m, ground_z, band_m: float = FLOOR_BAND_M):
    """(nf,) bool (numpy or jax, as z_m): the faces a requirement judges, centroid height z_m (nf,) m more than
    band_m above the floor top ground_z (m): the wall above the floor band (module docstring)."""
    return z_m > ground_z + band_m
ATOL = 1e-12                            # a rule holds within this of its bound (float noise of the columns)
_NAMES = {"mean": "mean_cm", "min": "min_cm", "max": "max_cm", "std": "std_cm", "nstd": "nstd",
          "coverage": "coverage", "cov": "coverage", "below_target": BELOW_TARGET, "missing_m3": MISSING,
          "missing": MISSING}
_UNIT_CM = {"cm": 1.0, "mm": 0.1, "m": 100.0, "": 1.0}


class GoalError(InputError):
    """A goal that cannot be built or used (a bad rule, a rule the objective does not take)."""


@dataclasses.dataclass(frozen=True)
class Rule:
    """One requirement `metric op value` (value in the metric's unit: cm for *_cm, a ratio otherwise);
    op "within" means |metric - value| <= tol. judged: "part", "face" or "m2" (module docstring; `column`)."""

    metric: str
    op: str
    value: float
    tol: float = 0.0
    judged: str = "part"

    def __post_init__(self):
        if self.op not in OPS:
            raise GoalError(f"rule op must be one of {', '.join(OPS)}, got {self.op!r}")
        if self.judged not in JUDGED:
            raise GoalError(f"a rule is judged per {' or '.join(JUDGED)}, got {self.judged!r}")
        if not (math.isfinite(self.value) and math.isfinite(self.tol)) or self.tol < 0:
            raise GoalError(f"rule {self.metric}: value and tolerance must be finite (tolerance >= 0)")
        if self.metric in (COVERAGE, BELOW_TARGET) and not 0.0 <= self.value <= 1.0:
            raise GoalError(f"{self.metric} must be in [0, 1], got {self.value:g}")
        if self.judged != "part" and not self.metric.endswith("_cm"):
            raise GoalError(f"rule {self.describe()}: only thickness rules are judged per {self.judged}")
        if self.judged == "face" and self.op == "within":
            raise GoalError(f"rule {self.describe()}: per face takes >= or <=, not a band")

    @property
    def column(self) -> str:
        """The statistic the rule compares (module docstring): the metric for "part"; min_cm (`>=`) or max_cm
        (`<=`) for "face" (every face holds it); `m2_` + metric for "m2" (over the 1 m² cell means)."""
        if self.judged == "face":
            return MIN if self.op == ">=" else "max_cm"
        return "m2_" + self.metric if self.judged == "m2" else self.metric

    @property
    def bound_cm(self) -> tuple | None:
        """(lo, hi) cm the face (or cell) thicknesses must lie in for a thickness rule that bounds them (min,
        a percentile, or any rule per face / per m²; None: no bound), else None: which faces fail it."""
        if not self.metric.endswith("_cm") or self.metric == "std_cm":
            return None
        if self.judged == "part" and self.metric in (MEAN,):
            return None
        if self.op == "within":
            return (self.value - self.tol, self.value + self.tol)
        return (self.value, None) if self.op == ">=" else (None, self.value)

    def gap(self, v, xp=None):
        """How far values v miss the rule (>= 0, 0 where it holds; NaN stays NaN): numpy (default) or jnp."""
        if xp is None:
            import numpy as xp
        if self.op == "within":
            return xp.maximum(xp.abs(v - self.value) - self.tol, 0.0)
        return xp.maximum(self.value - v, 0.0) if self.op == ">=" else xp.maximum(v - self.value, 0.0)

    def holds(self, v):
        """(n,) bool: v meets the rule (within ATOL; NaN never does). numpy."""
        import numpy as np

        v = np.asarray(v, np.float64)
        with np.errstate(invalid="ignore"):
            if self.op == "within":
                return np.abs(v - self.value) <= self.tol + ATOL
            return v >= self.value - ATOL if self.op == ">=" else v <= self.value + ATOL

    @property
    def scale(self) -> float:
        """What a gap is divided by when misses of several rules are added: the value for thicknesses (a
        relative miss), 1 for ratios."""
        return abs(self.value) or 1.0 if self.metric.endswith("_cm") else 1.0

    def describe(self) -> str:
        name = self.metric[:-3] if self.metric.endswith("_cm") else self.metric
        unit = " cm" if self.metric.endswith("_cm") else ""
        if self.op == "within":
            text = f"{name} {self.value:g} ± {self.tol:g}{unit}"
        else:
            text = f"{name} {'≥' if self.op == '>=' else '≤'} {self.value:g}{unit}"
        return text if self.judged == "part" else f"{text} per {self.judged}"


@dataclasses.dataclass(frozen=True)
class DesignLine:
    """The design line (theoretical excavation line): source, a standard profile name of `shotsim tunnel`
    (planner.tunnel.PROFILES), a polyline file (x z per line, m, the cross-section) or a mesh file; thickness_cm
    D: the design thickness inside it. Resolved to geometry by planner.design_line."""

    source: str
    thickness_cm: float = 0.0

    def __post_init__(self):
        if not self.source:
            raise GoalError("a design line needs a profile name or a file")
        if not (math.isfinite(self.thickness_cm) and self.thickness_cm >= 0):
            raise GoalError(f"--design-thickness must be a thickness >= 0 cm, got {self.thickness_cm!r}")

    @property
    def path(self) -> str:
        return self.source

    def describe(self) -> str:
        return f"design line {self.source} + {self.thickness_cm:g} cm"


def parse_rules(text: str) -> tuple:
    """"mean>=6cm,min>=40mm/m2,coverage>=0.9,mean=5±0.5cm,p5>=4cm,below_target<=0.05" -> a tuple of Rule
    (units cm, mm or m on thicknesses; `±` or `+-` for a tolerance; an optional `/face` or `/m2` judging).
    GoalError otherwise."""
    out = []
    for item in filter(None, (t.strip() for t in str(text).split(","))):
        num = r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?"
        m = re.fullmatch(rf"([a-z_]+[0-9]*)\s*(>=|<=|=)\s*({num})\s*(?:(?:±|\+-)\s*({num}))?\s*"
                         r"(cm|mm|m)?\s*(?:/\s*(face|m2))?", item)
        if not m:
            raise GoalError(f"bad rule {item!r}: expected NAME>=VALUE[unit], NAME<=VALUE or NAME=VALUE±TOL "
                            "(e.g. mean>=6cm, min>=40mm, coverage>=0.9, mean=5±0.5cm)")
        name, op, value, tol, unit, judged = m.groups()
        metric = _NAMES.get(name) or (f"{name}_cm" if re.fullmatch(r"p[0-9]+", name) else None)
        if metric is None:
            raise GoalError(f"bad rule {item!r}: unknown metric {name!r} (mean, min, max, std, nstd, coverage, pN, "
                            "below_target, missing_m3)")
        k = _UNIT_CM[unit or ""] if metric.endswith("_cm") else 1.0
        if unit and not metric.endswith("_cm"):
            raise GoalError(f"bad rule {item!r}: {name} has no unit")
        if op == "=" and tol is None:
            raise GoalError(f"bad rule {item!r}: '=' needs a tolerance (e.g. mean=5±0.5cm)")
        out.append(Rule(metric, "within" if op == "=" else op, float(value) * k, float(tol or 0.0) * k,
                        judged or "part"))
    return tuple(out)


def report_rules(target_mean_cm: float | None = 5.0, tol_cm: float = 0.5, min_coverage: float | None = 0.9) -> tuple:
    """The rules of the goal flags: the mean within tol_cm of target_mean_cm, coverage >= min_coverage (None
    leaves a rule out). GoalError for a negative tolerance or a coverage outside [0, 1]."""
    if not (tol_cm >= 0):
        raise GoalError(f"--tol-cm must be >= 0, got {tol_cm}")
    if min_coverage is not None and not 0 <= min_coverage <= 1:
        raise GoalError(f"--min-coverage must be in [0, 1], got {min_coverage}")
    rules = ()
    if target_mean_cm is not None:
        rules += (Rule(MEAN, "within", float(target_mean_cm), float(tol_cm)),)
    if min_coverage is not None:
        rules += (Rule(COVERAGE, ">=", float(min_coverage)),)
    return rules


@dataclasses.dataclass(frozen=True)
class Goal:
    """Among the sets whose metrics (read for `part`) meet every rule, the one whose `minimise` metric is the
    smallest, or closest to `target` when given. Frozen and hashable (a static argument under jit); the default
    is the `report` preset."""

    rules: tuple = report_rules()
    minimise: str = "nstd"
    target: float | None = None
    part: str = LINING
    design: DesignLine | None = None

    def __post_init__(self):
        if self.part not in PARTS:
            raise GoalError(f"part must be one of {', '.join(PARTS)}, got {self.part!r}")
        object.__setattr__(self, "rules", tuple(self.rules))

    # ---- construction ----------------------------------------------------------------------------------
    @classmethod
    def of(cls, target_mean_cm: float | None = 5.0, tol_cm: float = 0.5, min_coverage: float | None = 0.9,
           **kw) -> "Goal":
        """The goal of the goal flags (--target-mean-cm, --tol-cm, --min-coverage; None leaves a rule out) with
        the other fields as keywords (minimise, target, part)."""
        return cls(rules=report_rules(target_mean_cm, tol_cm, min_coverage), **kw)

    @classmethod
    def preset(cls, name: str) -> "Goal":
        """A named goal: PRESETS."""
        if name not in PRESETS:
            raise GoalError(f"unknown goal preset {name!r} (one of {', '.join(PRESETS)})")
        return PRESETS[name]

    @classmethod
    def parse(cls, text: str, **kw) -> "Goal":
        """A Goal from a rule list (`parse_rules`), the other fields as keywords."""
        return cls(rules=parse_rules(text), **kw)

    @classmethod
    def from_dict(cls, d: dict) -> "Goal":
        """A Goal from a mapping (a TOML table, a JSON object): preset (a name, the base), require (a rule list,
        replacing the preset's rules), minimise, target, part, design (a profile name or a file) and
        design_thickness_cm. GoalError for another key."""
        keys = {"preset", "require", "minimise", "target", "part", "design", "design_thickness_cm"}
        unknown = sorted(set(d) - keys)
        if unknown:
            raise GoalError(f"unknown goal key(s): {', '.join(unknown)} ({', '.join(sorted(keys))})")
        g = cls.preset(d["preset"]) if "preset" in d else cls()
        kw = {k: d[k] for k in ("minimise", "target", "part") if k in d}
        if "require" in d:
            kw["rules"] = parse_rules(d["require"])
        if "design" in d:
            kw["design"] = DesignLine(str(d["design"]), float(d.get("design_thickness_cm", 0.0)))
        return dataclasses.replace(g, **kw)

    # ---- the rules ---------------------------------------------------------------------------------------
    def rule(self, metric: str, op: str | None = None) -> Rule | None:
        """The first rule on metric (and op), or None."""
        return next((r for r in self.rules if r.metric == metric and (op is None or r.op == op)), None)

    @property
    def target_mean_cm(self) -> float | None:
        """The mean's target of a `mean_cm within` rule (cm), or None."""
        r = self.rule(MEAN, "within")
        return None if r is None else r.value

    @property
    def tol_cm(self) -> float:
        """The tolerance of the `mean_cm within` rule (cm; 0 without one)."""
        r = self.rule(MEAN, "within")
        return 0.0 if r is None else r.tol

    @property
    def min_coverage(self) -> float | None:
        """The bound of a `coverage >=` rule, or None."""
        r = self.rule(COVERAGE, ">=")
        return None if r is None else r.value

    def check_evaluable(self, *, has_target: bool | None = None) -> "Goal":
        """GoalError unless the goal can be evaluated on a layer: a target-relative rule (below_target,
        missing_m3) needs per-face targets: has_target says whether the layer has them (a design line given
        to a measured or simulated layer; target columns of sweep rows: True), None means the goal's own
        design line must be there."""
        for r in self.rules:
            if r.metric not in TARGET_METRICS:
                continue
            if has_target is False:
                raise GoalError(f"rule {r.describe()} needs a design line (--design PROFILE): this layer has no "
                                "per-face target")
            if has_target is None and self.design is None:
                raise GoalError(f"rule {r.describe()} needs a design line (--design PROFILE)")
        return self

    @property
    def min_cm(self) -> float:
        """t_min of the design line's target: the largest `min_cm >=` bound of any judging (cm; 0 without one)."""
        return max([r.value for r in self.rules if r.metric == MIN and r.op == ">="] + [0.0])

    def face_target_cm(self, overbreak_m, xp=None):
        """(nf,) cm: the target thickness per face, max(t_min, 100 overbreak_m + D) (module docstring).
        overbreak_m (nf,) m: signed depth of the rock behind the design line (planner.design_line.overbreak_m;
        negative: underbreak, rock inside the line). xp: numpy (default) or jnp. GoalError without a design."""
        if xp is None:
            import numpy as xp
        if self.design is None:
            raise GoalError("a per-face target needs a design line (--design PROFILE)")
        return xp.maximum(self.min_cm, 100.0 * xp.asarray(overbreak_m) + self.design.thickness_cm)

    def meets(self, get):
        """(n,) bool: every rule holds and the score is finite; get(name) -> (n,) values of a rule's column
        (`Rule.column`) or the minimised metric, read for self.part by the caller (a Parquet table's column, a
        dict of arrays)."""
        import numpy as np

        self.check_evaluable(has_target=True)          # a target rule reads its column; get says if it has none
        ok = np.isfinite(self.score(get))
        for r in self.rules:
            ok &= r.holds(get(r.column))
        return ok

    def score(self, get):
        """(n,) float64: what is minimised, |minimise - target| or the metric itself; NaN where undefined."""
        import numpy as np

        v = np.asarray(get(self.minimise), np.float64)
        return v if self.target is None else np.abs(v - float(self.target))

    def miss(self, get, xp=None):
        """(n,) the total miss: the sum over rules of gap / scale (0 where every rule holds): how far a set
        is from meeting the goal (the lining chooser's and `select`'s measure). xp: numpy (default) or jnp."""
        total = 0.0
        for r in self.rules:
            total = total + r.gap(get(r.column), xp) / r.scale
        return total

    # ---- conversions -------------------------------------------------------------------------------------
    def describe(self) -> str:
        sfx = {"3/3": " (one section)", LINING: " (lining)"}.get(self.part, f" (one section, {self.part})")
        aim = f"minimise {self.minimise}" if self.target is None else f"{self.minimise} closest to {self.target:g}"
        design = [self.design.describe()] if self.design is not None else []
        return ", ".join([r.describe() for r in self.rules] + design + [aim]) + sfx

    def objective_terms(self) -> dict:
        """The goal's part of the differentiable objective's static settings, in m (the one conversion: what
        shotsim.objective.ObjectiveSpec.of builds from): target_mean_m, the mean's target; mean_slack_m, a
        penalty-free slack of half its tolerance; min_coverage. GoalError for a goal the objective cannot take:
        no mean target > 0, no coverage bound, or any other rule (the objective minimises nstd). A goal that
        minimises concrete_m3_per_m: `concrete_terms`."""
        if self.minimise == CONCRETE:
            return concrete_terms(self)
        self.check_evaluable()
        if self.target_mean_cm is None or not self.target_mean_cm > 0:
            raise GoalError(f"--target-mean-cm must be > 0, got {self.target_mean_cm}")
        if self.min_coverage is None:
            raise GoalError("--min-coverage must be a number for the objective, got none")
        other = [r.describe() for r in self.rules if r not in (self.rule(MEAN, "within"), self.rule(COVERAGE, ">="))]
        if other:
            raise GoalError(f"the objective takes a mean target and a minimum coverage only, not {', '.join(other)}")
        return {"target_mean_m": self.target_mean_cm / 100, "mean_slack_m": self.tol_cm / 200,
                "min_coverage": self.min_coverage}

    def chooser_key(self) -> tuple:
        """(target_mean_cm, tol_cm, min_coverage): what the lining's increment chooser reads (sweep.json's
        lining identity records these)."""
        return (self.target_mean_cm, float(self.tol_cm), self.min_coverage)


PRESETS = {
    "report": Goal(),
    "bane-nor": Goal(rules=parse_rules("mean>=60mm,min>=40mm/m2"), minimise="mean_cm"),
}


# ------------------------------------------------------------------------------------------ least concrete
CONCRETE = "concrete_m3_per_m"          # the metric of the least-concrete objective (sweeps.concrete's column)
_SMOOTH_RULES = re.compile(r"(mean|min|max|p[0-9]+)_cm|coverage")


def concrete_terms(goal: Goal) -> dict:
    """The objective terms of a goal that minimises concrete per metre under its rules (shotsim.objective:
    concrete_m3_per_m plus a smooth penalty per rule): minimise "concrete" and rules, a tuple of (metric, op,
    value, tol) with thicknesses in m (mean_cm, min_cm, max_cm, pN_cm) and coverage as a ratio. Every judging
    reads the faces of the lining (per face or per m² alike: the smooth minimum over faces is the stricter).
    GoalError for a rule without a smooth form (std_cm, nstd) or a design line."""
    if goal.design is not None:
        raise GoalError("the least-concrete objective takes no design line yet")
    out = []
    for r in goal.rules:
        if not _SMOOTH_RULES.fullmatch(r.metric):
            raise GoalError(f"the least-concrete objective has no smooth form of {r.describe()} (mean, min, max, "
                            "pN, coverage)")
        k = 0.01 if r.metric.endswith("_cm") else 1.0
        out.append((r.metric, r.op, r.value * k, r.tol * k))
    return {"minimise": "concrete", "rules": tuple(out)}
