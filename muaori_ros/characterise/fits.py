"""Fits per module type from every specimen and cycle: thresholds and cavity curves.

Thresholds. Each specimen's snaps are fitted by the calibration (`estimation.calibration`, run
by the replay): per group and direction the mean over its cycles, their spread (within the
specimen) and their number. Over specimens: the type's mean is the mean of the specimens'
means (a specimen is the independent sample of a printed module type); its standard error
is their spread over the square root of their number (with one specimen, the cycles'
spread over the root of theirs); `spread_within_specimen` pools the specimens' own spreads;
`spread_between_specimens` is what the specimens' means spread beyond that (the variance of
the means less the within part's share of it, floored at 0); `spread`, what the library's
belief and the simulator's units use, is the two together.

Cavity curves. Each specimen's samples (cavity pressure and volume, tube-corrected, the
relaxations left out: `specimen_log`) are fitted with the library's own curve,
`V = sum over units of (V_rest + E(p)) + sum over groups of (units out x dV_pop)`, E the
type's elastic part (`C0 p_c tanh(p / p_c)`, `p_c` the stiffening on either side), by
least squares (scipy), the standard errors from the Jacobian. The rest volume is fitted
where the specimen was filled by the pump (its volume is absolute); otherwise the volume's
offset is a free parameter and the rest volume is not measured. A design of one module
type (one module, or several alike) gives that type's curve; a stack of several types sees
only their sum, so there the types' curves are fitted jointly: one scale per number for all
types (their ratios the library's) and a pop volume per group (each group's snaps show its
own). Over specimens every number is summarised as the thresholds are.

Both branches share the elastic shape (the library's model); the report gives each
branch's rest volume with its standard error and how far each branch's samples lie from
the fitted curve.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares

from ..model.actuator import Actuator
from ..model.library import ModuleType
from .specimen_log import SpecimenLog

ELASTIC_NUMBERS = ("compliance_ml_per_kpa", "stiffening_plus_kpa", "stiffening_minus_kpa")
# Bounds of the fitted numbers (mL, mL/kPa, kPa): wide, they only keep the search physical.
BOUNDS = {"rest_volume_ml": (0.0, 1e4), "compliance_ml_per_kpa": (1e-4, 1e2),
          "stiffening_plus_kpa": (1.0, 1e4), "stiffening_minus_kpa": (1.0, 1e4),
          "pop_volume_ml": (0.0, 1e3), "scale": (1e-3, 1e3), "offset_ml": (-1e4, 1e4),
          "hysteresis_ml": (-1e2, 1e2)}
# Samples a specimen's curve is fitted on, at most (evenly spaced over the usable ones).
MAX_FIT_SAMPLES = 8000
SIDES = ("plus", "minus")


@dataclass(frozen=True)
class Summary:
    """A number over specimens: its mean, their spread, the mean's standard error, how many."""

    value: float
    spread: float | None
    standard_error: float | None
    n: int

    def as_dict(self) -> dict:
        return {"value": self.value, "spread": self.spread,
                "standard_error": self.standard_error, "n": self.n}


@dataclass(frozen=True)
class ThresholdFit:
    mean_kpa: float
    spread_kpa: float                  # a unit's whole spread (between and within together)
    between_kpa: float | None          # over specimens, beyond what their cycles scatter
    within_kpa: float | None           # a specimen's own, from cycle to cycle
    standard_error_kpa: float | None
    n: int                             # snaps
    specimens: int
    per_specimen: tuple[tuple[str, float, float | None, int], ...] = ()   # (id, mean, std, n)

    def as_dict(self) -> dict:
        return {"mean": self.mean_kpa, "spread": self.spread_kpa, "between_specimens": self.between_kpa,
                "within_specimen": self.within_kpa, "standard_error": self.standard_error_kpa,
                "n": self.n, "specimens": self.specimens,
                "per_specimen": [{"specimen": s, "mean": m, "std": d, "n": n}
                                 for s, m, d, n in self.per_specimen]}


@dataclass
class CurveFit:
    """One specimen's cavity curve: per type name, each number and its standard error."""

    specimen: str
    values: dict[str, dict[str, float]]
    standard_errors: dict[str, dict[str, float]]
    rest_measured: bool
    joint: bool                        # several types: fitted with shared scales
    residual_rms_ml: float
    branch_residual_rms_ml: dict[int, float]
    branch_rest_volume_ml: dict[str, dict[int, tuple[float, float]]]   # per type: (value, error)
    samples: int
    hysteresis_ml: float = 0.0         # half the volume between the rising and falling curves


@dataclass
class TypeFit:
    """Everything fitted for one module type, over every specimen."""

    name: str
    module_type: ModuleType
    thresholds: dict[str, ThresholdFit] = field(default_factory=dict)
    cavity: dict[str, Summary] = field(default_factory=dict)
    rest_measured: bool = False
    joint: bool = False
    residual_rms_ml: float = math.nan
    branch_rest_volume_ml: dict[int, Summary] = field(default_factory=dict)
    keys: dict | None = None           # from tip tracking (key_poses), where there is some

    def as_dict(self) -> dict:
        out = {"thresholds_kpa": {side: fit.as_dict() for side, fit in self.thresholds.items()},
               "cavity": {name: s.as_dict() for name, s in self.cavity.items()},
               "rest_volume_measured": self.rest_measured, "curves_fitted_jointly": self.joint,
               "residual_rms_ml": self.residual_rms_ml,
               "branch_rest_volume_ml": {f"s{b}": s.as_dict()
                                         for b, s in self.branch_rest_volume_ml.items()}}
        if self.keys is not None:
            out["keys"] = {**self.keys, "keys": {key: {name: summary.as_dict() for name, summary in fields.items()}
                                                 for key, fields in self.keys["keys"].items()}}
        return out


# -- thresholds ------------------------------------------------------------------------------
def combine_thresholds(per_specimen: list[tuple[str, object]]) -> ThresholdFit | None:
    """One side of a group's threshold over specimens, from each specimen's calibration
    estimate ((id, ThresholdEstimate) pairs); None where no specimen saw a snap."""
    seen = [(s, e) for s, e in per_specimen if e.n > 0 and e.mean_kpa is not None]
    if not seen:
        return None
    means = np.array([e.mean_kpa for _, e in seen])
    counts = np.array([e.n for _, e in seen])
    dof = [(e.n - 1, e.std_kpa) for _, e in seen if e.n > 1 and e.std_kpa is not None]
    within = math.sqrt(sum(d * s * s for d, s in dof) / sum(d for d, _ in dof)) if dof else None
    mean = float(np.mean(means))
    between = None
    if len(seen) > 1:
        variance = float(np.var(means, ddof=1))
        standard_error = math.sqrt(variance / len(seen))
        share = (within ** 2) / float(np.mean(counts)) if within is not None else 0.0
        between = math.sqrt(max(variance - share, 0.0))
    else:
        standard_error = within / math.sqrt(int(counts[0])) if within is not None else None
    spread = math.hypot(between or 0.0, within or 0.0)
    return ThresholdFit(mean, spread, between, within, standard_error, int(counts.sum()), len(seen),
                        tuple((s, float(e.mean_kpa), e.std_kpa, int(e.n)) for s, e in seen))


# -- cavity curves ---------------------------------------------------------------------------
def _types_of(actuator: Actuator) -> list[str]:
    names = []
    for module_type in actuator.module_types:
        if module_type.name not in names:
            names.append(module_type.name)
    return names


def fit_curve(actuator: Actuator, log: SpecimenLog) -> CurveFit | None:
    """The specimen's cavity curve (None: too few usable samples)."""
    p, v = log.cavity_kpa[log.usable], log.cavity_ml[log.usable]
    counts, direction = log.units_out[log.usable], log.direction[log.usable]
    if len(p) < 20 or np.ptp(p) < 1.0:
        return None
    if len(p) > MAX_FIT_SAMPLES:
        keep = np.linspace(0, len(p) - 1, MAX_FIT_SAMPLES).astype(int)
        p, v, counts, direction = p[keep], v[keep], counts[keep], direction[keep]
    model = _CurveModel(actuator, log.rest_measured)
    solution = least_squares(lambda x: model.volume(x, p, counts, direction) - v, model.start(),
                             bounds=model.bounds(), x_scale="jac", method="trf")
    residual = solution.fun
    dof = max(len(residual) - len(solution.x), 1)
    sigma2 = float(residual @ residual) / dof
    covariance = _covariance(solution.jac, sigma2)
    values, errors = model.numbers(solution.x, covariance)
    hysteresis = float(dict(zip(model.names, solution.x))["hysteresis_ml"])
    branch = (counts.sum(axis=1) > 0).astype(int) if counts.shape[1] else np.zeros(len(p), int)
    rms = {b: float(np.sqrt(np.mean(residual[branch == b] ** 2))) for b in (0, 1) if np.any(branch == b)}
    rest = model.branch_rest(solution.x, covariance)
    return CurveFit(log.specimen, values, errors, log.rest_measured, model.joint,
                    float(np.sqrt(np.mean(residual ** 2))), rms, rest, len(p), hysteresis)


def _covariance(jac: np.ndarray, sigma2: float) -> np.ndarray:
    jtj = jac.T @ jac
    try:
        return sigma2 * np.linalg.pinv(jtj)
    except np.linalg.LinAlgError:
        return np.full(jtj.shape, np.nan)


class _CurveModel:
    """The parameter vector of a specimen's curve and the volume it predicts.

    One type: its rest volume (if measured, else an offset), C0, p_c+, p_c- and pop volume.
    Several: one scale each for the rest volumes (or an offset), C0, p_c+ and p_c- over the
    library's values, and each group's pop volume. Both: a hysteresis, half the volume
    between the rising and the falling curve at one pressure (what the tube's correction
    leaves, R q through the rig's own compliance, and the module's own friction): the
    branches are swept mostly one way each (s0 rising, s1 falling), so without it that
    offset would pass for part of the pop volume."""

    def __init__(self, actuator: Actuator, rest_measured: bool):
        self.actuator, self.rest_measured = actuator, rest_measured
        self.type_names = _types_of(actuator)
        self.joint = len(self.type_names) > 1
        self.prior = {t.name: t for t in actuator.module_types}
        self.units_of = {name: sum(1 for t in actuator.module_types if t.name == name)
                         for name in self.type_names}
        groups = actuator.diagram.groups
        self.group_types = [str(g.delta_mm) for g in groups]
        first = ["rest_volume_ml" if rest_measured else "offset_ml"]
        if self.joint:
            self.names = (["rest_scale"] if rest_measured else ["offset_ml"]) + \
                [f"{n}_scale" for n in ELASTIC_NUMBERS] + [f"pop_volume_ml:{g}" for g in self.group_types]
        else:
            only = self.type_names[0]
            self.names = first + list(ELASTIC_NUMBERS) + \
                (["pop_volume_ml"] if self.prior[only].bistable else [])
        self.names.append("hysteresis_ml")

    def start(self) -> np.ndarray:
        x = []
        for name in self.names:
            base = name.split(":")[0]
            if name.endswith("_scale"):
                x.append(1.0)
            elif name in ("offset_ml", "hysteresis_ml"):
                x.append(0.0)
            elif base == "pop_volume_ml" and ":" in name:
                x.append(self.prior[name.split(":")[1]].cavity.pop_volume_ml)
            else:
                x.append(getattr(self.prior[self.type_names[0]].cavity, base))
        return np.array(x, dtype=float)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        pairs = [BOUNDS["scale"] if n.endswith("_scale") else BOUNDS[n.split(":")[0]] for n in self.names]
        return np.array([a for a, _ in pairs]), np.array([b for _, b in pairs])

    def curves(self, x: np.ndarray) -> dict[str, dict[str, float]]:
        """Per type, the numbers x stands for (rest volume 0 where only an offset is fitted)."""
        given = dict(zip(self.names, x))
        out = {}
        for name in self.type_names:
            cavity = self.prior[name].cavity
            numbers = {}
            if self.joint:
                numbers["rest_volume_ml"] = cavity.rest_volume_ml * given["rest_scale"] \
                    if self.rest_measured else 0.0
                for number in ELASTIC_NUMBERS:
                    numbers[number] = getattr(cavity, number) * given[f"{number}_scale"]
                numbers["pop_volume_ml"] = given.get(f"pop_volume_ml:{name}", 0.0)
            else:
                numbers["rest_volume_ml"] = given["rest_volume_ml"] if self.rest_measured else 0.0
                numbers.update({n: given[n] for n in ELASTIC_NUMBERS})
                numbers["pop_volume_ml"] = given.get("pop_volume_ml", 0.0)
            out[name] = numbers
        return out

    def volume(self, x: np.ndarray, p: np.ndarray, counts: np.ndarray,
               direction: np.ndarray) -> np.ndarray:
        """Volume at each sample; `direction` the sweep's sign (+1 rising, -1 falling)."""
        given = dict(zip(self.names, x))
        total = given.get("offset_ml", 0.0) - given["hysteresis_ml"] * direction
        for name, numbers in self.curves(x).items():
            curve = replace(self.prior[name].cavity, rest_volume_ml=numbers["rest_volume_ml"],
                            compliance_ml_per_kpa=numbers["compliance_ml_per_kpa"],
                            stiffening_plus_kpa=numbers["stiffening_plus_kpa"],
                            stiffening_minus_kpa=numbers["stiffening_minus_kpa"])
            total += self.units_of[name] * (curve.rest_volume_ml + curve.elastic_volume_ml(p))
            if name in self.group_types:
                total += counts[:, self.group_types.index(name)] * numbers["pop_volume_ml"]
        return total

    def numbers(self, x: np.ndarray, covariance: np.ndarray):
        """Per type, each number and its standard error (the Jacobian's, mapped through the
        scales where the types share them)."""
        values = self.curves(x)
        errors: dict[str, dict[str, float]] = {}
        sd = dict(zip(self.names, np.sqrt(np.maximum(np.diag(covariance), 0.0))))
        for name, numbers in values.items():
            cavity = self.prior[name].cavity
            own = {}
            for number in numbers:
                if self.joint and number == "pop_volume_ml":
                    own[number] = sd.get(f"pop_volume_ml:{name}", math.nan)
                elif self.joint:
                    key = "rest_scale" if number == "rest_volume_ml" else f"{number}_scale"
                    own[number] = getattr(cavity, number) * sd.get(key, math.nan)
                else:
                    own[number] = sd.get(number, math.nan)
            errors[name] = own
        for name in values:
            dropped = ([] if self.rest_measured else ["rest_volume_ml"]) + \
                ([] if self.prior[name].bistable else ["pop_volume_ml"])     # a K module pops nothing
            for number in dropped:
                values[name].pop(number)
                errors[name].pop(number)
        return values, errors

    def branch_rest(self, x: np.ndarray, covariance: np.ndarray) -> dict[str, dict[int, tuple[float, float]]]:
        """Per type, a module's volume at 0 kPa on branch s0 (its rest volume) and s1 (plus
        its pop volume), each with its standard error (only where the rest volume was
        measured: otherwise the volumes are not absolute)."""
        if not self.rest_measured:
            return {}
        out = {}
        for name in self.type_names:
            branches = (0, 1) if self.prior[name].bistable else (0,)
            out[name] = {}
            for branch in branches:
                def volume(y, branch=branch, name=name):
                    numbers = self.curves(y)[name]
                    return numbers["rest_volume_ml"] + branch * numbers["pop_volume_ml"]
                value = volume(x)
                gradient = np.zeros(len(x))
                for i in range(len(x)):
                    shifted = x.copy()
                    shifted[i] += 1e-6 * max(1.0, abs(x[i]))
                    gradient[i] = (volume(shifted) - value) / (shifted[i] - x[i])
                out[name][branch] = (value, math.sqrt(max(float(gradient @ covariance @ gradient), 0.0)))
        return out


# -- over specimens --------------------------------------------------------------------------
def summarise(values: list[float], errors: list[float]) -> Summary:
    """A number over specimens (with one, its own fit's standard error)."""
    array = np.asarray(values, float)
    if len(array) == 1:
        error = errors[0] if errors and math.isfinite(errors[0]) else None
        return Summary(float(array[0]), None, error, 1)
    spread = float(np.std(array, ddof=1))
    return Summary(float(np.mean(array)), spread, spread / math.sqrt(len(array)), len(array))


def fit_curves(actuator: Actuator, logs: list[SpecimenLog]) -> list[CurveFit | None]:
    """Each specimen's cavity curve (None where its log has too little to fit)."""
    return [fit_curve(actuator, log) for log in logs]


def stack_rest_volume_ml(actuator: Actuator, curve: CurveFit | None) -> float:
    """The whole stack's rest volume by one specimen's fit (NaN where not measured)."""
    if curve is None or not curve.rest_measured:
        return math.nan
    return float(sum(curve.values[t.name]["rest_volume_ml"] for t in actuator.module_types))


def fit_types(actuator: Actuator, logs: list[SpecimenLog],
              curves: list[CurveFit | None] | None = None) -> dict[str, TypeFit]:
    """Every module type of the design, fitted from every specimen's log (and its curve fit,
    `fit_curves`, when the caller has it already)."""
    fits = {name: TypeFit(name, next(t for t in actuator.module_types if t.name == name))
            for name in _types_of(actuator)}
    for i, group in enumerate(actuator.diagram.groups):
        fit = fits[str(group.delta_mm)]
        for side in SIDES:
            combined = combine_thresholds([(log.specimen, log.thresholds[group.delta_mm][side])
                                           for log in logs if group.delta_mm in log.thresholds])
            if combined is not None:
                fit.thresholds[side] = combined
    curves = [c for c in (curves if curves is not None else fit_curves(actuator, logs)) if c is not None]
    for name, fit in fits.items():
        if not curves:
            continue
        fit.rest_measured = all(c.rest_measured for c in curves)
        fit.joint = curves[0].joint
        for number in curves[0].values[name]:
            if number == "rest_volume_ml" and not fit.rest_measured:
                continue
            fit.cavity[number] = summarise([c.values[name][number] for c in curves],
                                           [c.standard_errors[name][number] for c in curves])
        fit.residual_rms_ml = float(np.sqrt(np.mean([c.residual_rms_ml ** 2 for c in curves])))
        for branch in (0, 1):
            rests = [c.branch_rest_volume_ml[name][branch] for c in curves
                     if branch in c.branch_rest_volume_ml.get(name, {})]
            if rests and len(rests) == len(curves):
                fit.branch_rest_volume_ml[branch] = summarise([r[0] for r in rests], [r[1] for r in rests])
    return fits
