"""Integrators of the plant between events: quasi-static, exact piecewise, and scipy's ODE solvers.

The continuous state is the pressure at the pump-side node `p1` (it lumps syringe, tube wall,
fittings and water compliance `C1`) and the cavity pressure `pa` (docs/numerics.md):

    C1 dp1/dt = Q - (p1 - pa) / R,        Ca(pa) dpa/dt = (p1 - pa) / R - Q_leak

with the pump flow `Q` and leak constant over a segment. Every engine runs one segment from
t0 until t1 or until a pressure reaches one of the segment's levels (`Levels`), returning the
state there, which level it hit, and a dense output for sampling in between. All engines
work in mL, kPa and s; flows in mL/s.
"""
from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from muaori_ros.errors import SimulationError

from .cavity import CavityStack
from .scalar_solve import solve_with_drop

log = logging.getLogger(__name__)

PRESSURE_SCALE_KPA = 100.0   # the ODE solvers integrate p / 100 kPa (docs/numerics.md: scaling)
LEVEL_NAMES = ("cavity_up", "cavity_down", "pump_up", "pump_down")


@dataclass(frozen=True)
class Levels:
    """Pressures that end a segment when reached in the given direction (inf: none)."""

    cavity_up: float = math.inf
    cavity_down: float = -math.inf
    pump_up: float = math.inf
    pump_down: float = -math.inf


@dataclass
class Segment:
    t_end: float
    p1: float
    pa: float
    hit: str | None                           # a LEVEL_NAMES entry, "knot" or "turn" (a
                                              # restart on a cavity curve's piece), None at t1
    dense: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    steps: int = 0
    rhs_evaluations: int = 0


class SolverGaveUp(SimulationError):
    """An ODE solver could not finish the scene; the message is one line naming the method,
    the time and what to use instead. Not a bad input: the run was tried and did not end."""


class StepBudgetExceeded(SolverGaveUp):
    """An ODE solver used more right-hand-side evaluations than the scene allows."""


class QuasiStaticEngine:
    """R C -> 0: pressure from volume bookkeeping on the current branches; events closed form.

    The elastic volume `X = C1 p1 + E(pa)` (node plus cavity, pops excluded) grows as
    `(Q - Q_leak) t`. On the slow manifold both pressures move together, so the node takes
    its share of the flow and the tube carries `q(pa) = (Ca Q + C1 Q_leak) / (C1 + Ca)`;
    then `p1 = pa + R q(pa)` and `pa` solves `C1 (pa + R q(pa)) + E(pa) = X`. A cavity
    level L is reached when `X = G(L)`, `G(p) = C1 (p + R q(p)) + E(p)`: a closed form for
    any monotone cavity curve. Only the O(tau) relaxation after a jump is missed.
    """

    name = "quasi-static"
    dynamic = False

    def __init__(self, cavity: CavityStack, resistance: float, node_compliance: float):
        self.cavity, self.r, self.c1 = cavity, resistance, node_compliance
        self._levels_seen: dict[tuple, tuple[float, float]] = {}
        self._manifold_point: tuple | None = None   # (p1, pa, flow, leak) the last segment ended on
        self._reachable: tuple = (None, math.nan, math.nan, ())   # (levels, flow, leak, levels reachable)
        self._last_solve: tuple = (math.nan,) * 5                 # (x, flow, leak, guess, pa)

    def tube_flow(self, pa, flow, leak):
        ca = self.cavity.compliance(pa)
        return (ca * flow + self.c1 * leak) / (self.c1 + ca)

    def g(self, pa, flow, leak):
        return self.c1 * (pa + self.r * self.tube_flow(pa, flow, leak)) + self.cavity.elastic_ml(pa)

    def solve(self, x, flow, leak, guess):
        """pa on the manifold for elastic volume(s) x (fixed point on the tiny R q term)."""
        if isinstance(x, float):
            return self._solve_scalar(x, flow, leak, float(guess))
        pa = np.asarray(guess, dtype=float)
        for _ in range(50):
            drop = self.c1 * self.r * self.tube_flow(pa, flow, leak)
            new = self.cavity.pressure_for(np.asarray(x) - drop, self.c1, pa)
            if np.all(np.abs(new - pa) <= 1e-13 * (1.0 + np.abs(pa))):
                return new
            pa = new
        return pa

    def _solve_scalar(self, x: float, flow: float, leak: float, pa: float,
                      at_pa: tuple[float, float] | None = None) -> float:
        """`solve` for one elastic volume, on floats (the plant's per-sample path): the same
        expressions as `tube_flow` and `pressure_for` (scalar_solve.solve_with_drop), with
        the cavity's (elastic, compliance) asked once per pressure; `at_pa` is the
        cavity's point at `pa` when the caller has it.

        A pure function of its arguments: the last answer is kept, for the samples of a
        stopped pump, which ask the same again (inputs of 0 are not matched, so a -0.0
        never takes a +0.0's answer)."""
        last = self._last_solve
        if x == last[0] and pa == last[3] and flow == last[1] and leak == last[2] \
                and x != 0.0 and pa != 0.0:
            return last[4]
        c1, cavity = self.c1, self.cavity
        if cavity.is_piecewise_linear:   # the closed form inside the same fixed point
            guess, c1r = pa, c1 * self.r
            for _ in range(50):
                ca = cavity.scalar_point(pa)[1]
                new = cavity.pressure_for(x - c1r * ((ca * flow + c1 * leak) / (c1 + ca)), c1, pa)
                if abs(new - pa) <= 1e-13 * (1.0 + abs(pa)):
                    pa = new
                    break
                pa = new
        else:
            guess = pa
            pa = solve_with_drop(cavity.scalar_point, c1, c1 * self.r, flow, leak, x, pa, at_pa)
        self._last_solve = (x, flow, leak, guess, pa)
        return pa

    def pump_pressure(self, pa, flow, leak):
        return pa + self.r * self.tube_flow(pa, flow, leak)

    def elastic_volume(self, p1, pa):
        return self.c1 * p1 + float(self.cavity.elastic_ml(pa))

    def project(self, p1, pa, flow, leak=0.0):
        """The point on the slow manifold with the same elastic volume, at this flow."""
        pa_new = float(self.solve(self.elastic_volume(p1, pa), flow, leak, pa))
        return float(self.pump_pressure(pa_new, flow, leak)), pa_new

    def reset_after_snap(self, p1, pa, pop_change_ml, flow, leak=0.0):
        """Instantaneous equilibration: the whole fluid volume is kept, node included."""
        x = self.elastic_volume(p1, pa) - pop_change_ml
        pa_new = float(self.solve(x, flow, leak, pa))
        return float(self.pump_pressure(pa_new, flow, leak)), pa_new

    def _level_volume(self, at_pump: bool, level: float, flow: float, leak: float):
        """(cavity pressure of a level, elastic volume G there): a pure function of its
        arguments, kept because the same few levels (thresholds, the stall pressure) come
        back at every segment of a run."""
        key = (at_pump, level, flow, leak)
        found = self._levels_seen.get(key)
        if found is None:
            cavity_level = (self._cavity_level_for_pump(level, flow, leak, level - self.r * flow)
                            if at_pump else level)
            found = (cavity_level, float(self.g(cavity_level, flow, leak)))
            if len(self._levels_seen) > 4096:
                self._levels_seen.clear()
            self._levels_seen[key] = found
        return found

    def _cavity_level_for_pump(self, level, flow, leak, guess):
        pa = guess
        for _ in range(50):
            new = level - self.r * float(self.tube_flow(pa, flow, leak))
            if abs(new - pa) <= 1e-13 * (1.0 + abs(pa)):
                return new
            pa = new
        return pa

    def segment(self, t0, t1, p1, pa, flow, leak, levels: Levels) -> Segment:
        # A segment that starts where the last one ended on the manifold (same flow and
        # leak) is on it already: projecting again would return the same point to ~1e-13.
        if (p1, pa, flow, leak) != self._manifold_point:
            p1, pa = self.project(p1, pa, flow, leak)
        rate = flow - leak
        c1, point = self.c1, self.cavity.scalar_point
        at_pa = point(pa) if isinstance(pa, float) else None
        x0 = c1 * p1 + float(at_pa[0]) if at_pa is not None else self.elastic_volume(p1, pa)
        hit = None
        if rate != 0.0:
            # the earliest level reached: (time, name, cavity pressure), ties by name
            for name, level, volume, rising in self._reachable_levels(levels, flow, leak):
                if (level > pa) == rising:
                    candidate = (t0 + (volume - x0) / rate, name, level)
                    if hit is None or candidate < hit:
                        hit = candidate
        if hit is not None and hit[0] <= t1:
            t_end, name, pa_end = hit
        else:
            t_end, name = t1, None
            pa_end = float(self._solve_scalar(x0 + rate * (t1 - t0), flow, leak, pa, at_pa))
        if isinstance(pa_end, float):   # pump_pressure, on floats
            ca = point(pa_end)[1]
            p1_end = float(pa_end + self.r * ((ca * flow + c1 * leak) / (c1 + ca)))
        else:
            p1_end = float(self.pump_pressure(pa_end, flow, leak))
        self._manifold_point = (p1_end, pa_end, flow, leak)
        if name is not None and name.startswith("pump"):
            p1_end = levels.pump_up if name == "pump_up" else levels.pump_down
            self._manifold_point = None

        def dense(times):
            x = x0 + rate * (np.asarray(times, dtype=float) - t0)
            pa_t = self.solve(x, flow, leak, np.full(x.shape, pa))
            return self.pump_pressure(pa_t, flow, leak), pa_t

        return Segment(t_end, p1_end, pa_end, name, dense)

    def _reachable_levels(self, levels: Levels, flow: float, leak: float) -> tuple:
        """(name, cavity pressure, elastic volume there, rising) of each finite level the
        net flow moves towards, kept while the levels, flow and leak stay (every segment
        of a phase asks)."""
        if levels is self._reachable[0] and flow == self._reachable[1] and leak == self._reachable[2]:
            return self._reachable[3]
        rising_flow = flow - leak > 0
        reachable = []
        for name, level in (("cavity_up", levels.cavity_up), ("cavity_down", levels.cavity_down),
                            ("pump_up", levels.pump_up), ("pump_down", levels.pump_down)):
            rising = name.endswith("_up")
            if math.isfinite(level) and rising_flow == rising:
                reachable.append((name, *self._level_volume(name.startswith("pump"), level, flow,
                                                            leak), rising))
        self._reachable = (levels, flow, leak, tuple(reachable))
        return self._reachable[3]


class ExactEngine:
    """Closed-form RC response on each linear piece of piecewise-linear cavity curves.

    On a piece of slope Ca: with d = p1 - pa and 1/tau = (1/C1 + 1/Ca) / R,
    d(t) = d_inf + (d0 - d_inf) e^(-t/tau),  d_inf = tau (Q/C1 + Q_leak/Ca),
    pa(t) = pa0 + s t + k (1 - e^(-t/tau)),  s = (Q - Q_leak)/(C1 + Ca),
    k = (d0 - d_inf) tau / (R Ca).
    pa has at most one extremum per piece, so every level crossing is bracketed on a
    monotone interval and found with brentq; knots of the curve end a piece like a level.
    """

    name = "exact"
    dynamic = True

    def __init__(self, cavity: CavityStack, resistance: float, node_compliance: float):
        if not cavity.is_piecewise_linear:
            raise SimulationError("the exact engine needs piecewise_linear cavity curves "
                                  "(library: cavity.form); use an ODE method for tanh curves")
        self.cavity, self.r, self.c1 = cavity, resistance, node_compliance
        self.line = cavity.piecewise_linear
        self.slopes = self.line.piece_slopes()

    def reset_after_snap(self, p1, pa, pop_change_ml, flow, leak=0.0):
        """The cavity's fluid cannot move through R in zero time: its volume is kept."""
        target = float(self.cavity.elastic_ml(pa)) - pop_change_ml
        return p1, float(self.cavity.pressure_for(target, 0.0, pa))

    def _piece(self, p1, pa, flow, leak):
        return _linear_piece(self.line, self.slopes, self.r, p1, pa, flow, leak)

    def segment(self, t0, t1, p1, pa, flow, leak, levels: Levels) -> Segment:
        ca, knot_low, knot_high = self._piece(p1, pa, flow, leak)
        c1, r = self.c1, self.r
        tau, s, d_inf, k = _piece_motion(r, c1, ca, p1, pa, flow, leak)
        d0 = p1 - pa

        def pa_at(dt):
            return pa + s * dt - k * np.expm1(-np.asarray(dt) / tau)

        def p1_at(dt):
            return pa_at(dt) + d_inf + (d0 - d_inf) * np.exp(-np.asarray(dt) / tau)

        horizon = t1 - t0
        cuts = [0.0]
        t_star = _extremum_time(tau, s, k)     # the one extremum of pa (overshoot/undershoot)
        if 0.0 < t_star < horizon:
            cuts.append(t_star)
        cuts.append(horizon)
        # p1 = pa + d; d is monotone, pa has the extremum above: p1' = s + (k/tau - (d0-d_inf)/tau) e
        coefficient = (k - (d0 - d_inf)) / tau
        p1_cuts = [0.0]
        if coefficient * s < 0 and -coefficient / s > 1.0:
            t_star = tau * math.log(-coefficient / s)
            if 0.0 < t_star < horizon:
                p1_cuts.append(t_star)
        p1_cuts.append(horizon)
        candidates = []
        for name, level, function, intervals in (
                ("cavity_up", levels.cavity_up, pa_at, cuts),
                ("cavity_down", levels.cavity_down, pa_at, cuts),
                ("knot_up", knot_high, pa_at, cuts),        # end of the linear piece
                ("knot_down", knot_low, pa_at, cuts),
                ("pump_up", levels.pump_up, p1_at, p1_cuts),
                ("pump_down", levels.pump_down, p1_at, p1_cuts)):
            if not math.isfinite(level):
                continue
            found = _first_crossing(function, level, name.endswith("_up"), intervals)
            if found is not None:
                candidates.append((found, name, level))
        # On a tie a level wins over a knot ("cavity_*" sorts before "knot_*").
        hit = min(candidates) if candidates else None
        if hit is not None:
            dt, name, level = hit
            on_cavity = not name.startswith("pump")
            pa_end = level if on_cavity else float(pa_at(dt))
            p1_end = float(p1_at(dt)) if on_cavity else level
            hit_name = "knot" if name.startswith("knot") else name
        else:
            dt, hit_name = horizon, None
            pa_end, p1_end = float(pa_at(dt)), float(p1_at(dt))

        def dense(times):
            dts = np.asarray(times, dtype=float) - t0
            return p1_at(dts), pa_at(dts)

        return Segment(t0 + dt, p1_end, pa_end, hit_name, dense)


def _linear_piece(line, slopes, r, p1, pa, flow, leak) -> tuple[float, float, float]:
    """(compliance, lower knot, upper knot) of the linear piece the cavity pressure moves in
    from (p1, pa): on a knot, the piece it is heading into."""
    velocity = (p1 - pa) / r - leak          # sign of dpa/dt at t0 (times Ca > 0)
    going_up = velocity > 0 or (velocity == 0 and flow - leak >= 0)
    j = int(line.piece_of(pa, going_up))
    knots = line.knots
    low = knots[j - 1] if j > 0 else -math.inf
    high = knots[j] if j < len(knots) else math.inf
    return float(slopes[j]), low, high


def _piece_motion(r, c1, ca, p1, pa, flow, leak) -> tuple[float, float, float, float]:
    """(tau, s, d_inf, k) of the closed form on a linear piece of slope ca (ExactEngine)."""
    tau = r * c1 * ca / (c1 + ca)
    d_inf = tau * (flow / c1 + leak / ca)
    return tau, (flow - leak) / (c1 + ca), d_inf, (p1 - pa - d_inf) * tau / (r * ca)


def _extremum_time(tau, s, k) -> float:
    """When pa(t) = pa0 + s t - k expm1(-t / tau) turns (inf: never)."""
    if k * s < 0 and -k / (tau * s) > 1.0:
        return tau * math.log(-k / (tau * s))
    return math.inf


def _first_crossing(function, level, rising, cuts):
    """Earliest dt where a piecewise-monotone function reaches `level` from the right side."""
    for a, b in zip(cuts, cuts[1:]):
        fa, fb = float(function(a)) - level, float(function(b)) - level
        if (rising and fa < 0.0 <= fb) or (not rising and fa > 0.0 >= fb):
            if fb == 0.0:
                return b
            return brentq(lambda t: float(function(t)) - level, a, b, xtol=1e-15, rtol=8.9e-16,
                          maxiter=200)
    return None


class IvpEngine:
    """scipy.integrate.solve_ivp on the two-pressure ODE, restarted at every event.

    The state is the tube's drop d = p1 - pa and the cavity pressure pa:
    C1 dd/dt = Q - d/R - C1 (d/R - Q_leak)/Ca,  Ca dpa/dt = d/R - Q_leak. Integrated as
    (p1, pa), a stiff node holds its drop in the few digits p1 and pa do not share, and 1/C1
    amplifies their rounding (1e-12 mL/kPa, 1e-6 kPa s/mL: a drop of 1.7e-7 kPa on 5 kPa, the
    rounding of Q - q magnified to 1e3 kPa/s, BDF crawling at 2000 steps a piece); as d it
    keeps its own. Pressures are integrated in units of 100 kPa so the default error control stays on; the
    implicit methods get the analytic Jacobian (cavity compliance's slope by a difference);
    aggregated guards (one level up, one level down per pressure) avoid arbitrary ordering
    of simultaneous roots. A right-hand-side budget turns a solver that crawls (explicit
    methods on stiff scenes) into an error instead of a hang. Each segment is integrated in
    its own time from 0, so that the fast transient after a restart is resolved where floats
    are dense. With piecewise-linear cavity curves a segment ends at the next knot, as in the
    exact engine: the compliance jumps there, and a step across the jump is a step across a
    discontinuous right-hand side that the solvers' error control does not see (Radau, rigid
    water, 1e-9 mL/kPa: 2e-3 mL of volume balance and 13 ms of end time lost that way; with
    the knots, 1e-14 mL). Not for LSODA: restarted on a knot with the tube's drop relaxed,
    it stays with its non-stiff method at steps of the tube's time constant (4.5 million
    right-hand sides for one 16 s piece of rigid water), and across knots it errs by about
    1e-8 of the volume moved.
    """

    dynamic = True
    IMPLICIT = ("Radau", "BDF", "LSODA")

    def __init__(self, cavity: CavityStack, resistance: float, node_compliance: float,
                 method: str = "LSODA", rtol: float = 1e-8, atol_kpa: float = 1e-7,
                 max_step_s: float = math.inf, max_rhs_evaluations: int = 2_000_000):
        self.cavity, self.r, self.c1 = cavity, resistance, node_compliance
        self.name = method
        self.method, self.rtol, self.atol = method, rtol, atol_kpa / PRESSURE_SCALE_KPA
        self.max_step, self.budget = max_step_s, max_rhs_evaluations
        if cavity.is_piecewise_linear:
            self._slopes = cavity.piecewise_linear.piece_slopes()
        self._noted: set[str] = set()

    reset_after_snap = ExactEngine.reset_after_snap

    def segment(self, t0, t1, p1, pa, flow, leak, levels: Levels) -> Segment:
        r, c1, cavity, scale = self.r, self.c1, self.cavity, PRESSURE_SCALE_KPA
        count = [0]
        budget = self.budget

        piece = None
        if cavity.is_piecewise_linear and self.method != "LSODA":   # (compliance, knots)
            line = cavity.piecewise_linear
            piece = _linear_piece(line, self._slopes, r, p1, pa, flow, leak)

        def compliance(pa_):
            return piece[0] if piece is not None else float(cavity.compliance(pa_))

        def rhs(t, y):
            count[0] += 1
            if count[0] > budget:
                raise StepBudgetExceeded(
                    f"{self.method}: more than {budget} right-hand-side evaluations in one "
                    f"segment at t = {t0 + t:.6g} s (stiff scene: use an implicit method or "
                    "quasi-static mode)")
            q_tube = y[0] * scale / r
            into_cavity = (q_tube - leak) / compliance(y[1] * scale)
            return np.array([(flow - q_tube) / c1 - into_cavity, into_cavity]) / scale

        def jacobian(t, y):
            drop, pa_ = y * scale
            ca = compliance(pa_)
            dca = 0.0
            if piece is None:
                h = 1e-6 * (1.0 + abs(pa_))
                dca = (float(cavity.compliance(pa_ + h)) - ca) / h
            stiffening = (drop / r - leak) * dca / ca ** 2   # d(into_cavity)/dpa, negated
            return np.array([[-1.0 / (r * c1) - 1.0 / (r * ca), stiffening],
                             [1.0 / (r * ca), -stiffening]])

        events, names, values = [], [], []
        knots, t_stop = (), t1
        if piece is not None:
            # A segment that starts on a knot (the last one ended there) leaves it, and can
            # come back only after pa turns: its guard would fire at once (the solver's first
            # steps do not move pa off it), so it is armed only after the turn, which on a
            # linear piece is known. Up to the turn the segment runs without it.
            ca, low, high = piece
            knots = (("knot_up", 1, high), ("knot_down", 1, low))
            if pa in (low, high):
                tau, s, _, k = _piece_motion(r, c1, ca, p1, pa, flow, leak)
                turn = _extremum_time(tau, s, k)
                if turn < t1 - t0:
                    t_stop = t0 + turn
                knots = knots[:1] if pa == low else knots[1:]
        for name, index, level in (("cavity_up", 1, levels.cavity_up),
                                   ("cavity_down", 1, levels.cavity_down),
                                   ("pump_up", 0, levels.pump_up),
                                   ("pump_down", 0, levels.pump_down), *knots):
            if math.isfinite(level):
                events.append(_guard(index == 0, level / scale,
                                     1.0 if name.endswith("_up") else -1.0))
                names.append(name)
                values.append(level)
        options = {"rtol": self.rtol, "atol": self.atol, "max_step": self.max_step}
        if self.method in self.IMPLICIT:
            options["jac"] = jacobian
        # In the segment's own time, from 0: the fast transient after a restart sits where
        # floats are dense (at t0 = 100 s their spacing is 1.4e-14 s, and a rigid node's time
        # constant can be far shorter).
        with warnings.catch_warnings(record=True) as said:   # LSODA's, as a one-line note
            warnings.simplefilter("always")
            try:
                solution = solve_ivp(rhs, (0.0, t_stop - t0), np.array([p1 - pa, pa]) / scale,
                                     method=self.method, events=events or None,
                                     dense_output=True, **options)
            except SimulationError:   # the step budget, or the cavity refusing a pressure
                raise
            except ValueError as exc:   # scipy refusing its own steps (two at the same time)
                raise SolverGaveUp(self._failure(t0, str(exc))) from None
        notes = sorted({str(w.message).strip() for w in said})
        if solution.status == -1:
            raise SolverGaveUp(self._failure(t0 + solution.t[-1], "; ".join(
                [solution.message.rstrip("."), *notes])))
        for note in notes:
            if note not in self._noted:      # once a run: the self-check tells what it cost
                self._noted.add(note)
                log.warning("%s from t = %.6g s: %s", self.method, t0, note)
        hit, t_end, y_end = None, t_stop, _pressures(solution.y[:, -1] * scale)
        if events:
            for name, level, times, states in zip(names, values, solution.t_events,
                                                  solution.y_events):
                # on a tie a level wins over a knot (levels come first)
                if len(times) and (hit is None or t0 + times[0] < t_end):
                    hit, t_end, y_end = name, t0 + float(times[0]), _pressures(states[0] * scale)
                    y_end[0 if name.startswith("pump") else 1] = level
        if hit is not None and hit.startswith("knot"):
            hit = "knot"
        elif hit is None and t_stop < t1:
            hit = "turn"            # pa turned on the piece: go on with every knot armed
        if not np.all(np.isfinite(y_end)):
            raise SolverGaveUp(f"{self.method} returned a non-finite pressure at t = {t_end} s")
        sol = solution.sol

        def dense(times):
            drop, pa_ = sol(np.asarray(times, dtype=float) - t0) * scale
            return drop + pa_, pa_

        return Segment(t_end, float(y_end[0]), float(y_end[1]), hit, dense,
                       steps=len(solution.t) - 1, rhs_evaluations=solution.nfev)

    def _failure(self, t: float, message: str) -> str:
        """One line: where the solver gave up, what it said, and what to use instead."""
        return (f"{self.method} failed at t = {t:.6g} s ({message.rstrip('.')}; tube time "
                f"constant R C = {self.r * self.c1:.3g} s): use --mode quasi-static (exact on "
                "the slow manifold) or, with piecewise-linear cavity curves, the exact engine")


def _pressures(state) -> np.ndarray:
    """(p1, pa) from the integrated (p1 - pa, pa)."""
    return np.array([state[0] + state[1], state[1]])


def _guard(at_pump: bool, level_scaled: float, direction: float):
    """A terminal event on the pump pressure (drop + pa) or the cavity pressure."""
    if at_pump:
        def guard(t, y):
            return y[0] + y[1] - level_scaled
    else:
        def guard(t, y):
            return y[1] - level_scaled
    guard.terminal = True
    guard.direction = direction
    return guard
