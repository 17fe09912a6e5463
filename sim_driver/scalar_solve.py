"""The cavity equation on one float: safeguarded Newton, with or without the tube's drop.

`solve_increasing` finds p with `node_compliance * p + elastic(p) = target` (a strictly
increasing left side), the scalar path of `CavityStack.pressure_for`. `solve_with_drop`
is the quasi-static plant's per-sample solve (engines.QuasiStaticEngine): the same Newton
inside a fixed point on the small resistive term, target `x - C1 R q(p)` with the tube
flow `q(p) = (Ca(p) Q + C1 Q_leak) / (C1 + Ca(p))`. Both take the cavity as `point(p)` =
(elastic(p), compliance(p)) (`CavityStack.scalar_point`) and ask it once per pressure:
where a Newton step ends on a pressure it has evaluated, that answer is carried on.

One loop for both, in one function: the plant runs it at every sensor sample, and the
Python calls of a solver split into layers cost more than its arithmetic.
"""
from __future__ import annotations

import math

from muaori_ros.errors import SimulationError

NEWTON_TOLERANCE_KPA = 1e-12   # relative step that ends a Newton solve (times 1 + |p|)
DROP_TOLERANCE_KPA = 1e-13     # relative change that ends the fixed point on the drop
NEWTON_ITERATIONS = 200
DROP_PASSES = 50


def solve_increasing(point, node_compliance: float, target: float, guess: float) -> float:
    """p with node_compliance * p + elastic(p) = target."""
    return _solve(point, node_compliance, None, target, guess, None)


def solve_with_drop(point, node_compliance: float, drop_factor: float, flow: float, leak: float,
                    x: float, guess: float, at_guess: tuple[float, float] | None = None) -> float:
    """pa with C1 pa + elastic(pa) = x - drop_factor q(pa) (drop_factor = C1 R): the
    fixed point on the drop, at most DROP_PASSES Newton solves, each from the last."""
    return _solve(point, node_compliance, (drop_factor, flow, leak), x, guess, at_guess)


def _solve(point, c1, tube, x, pa, at_pa):
    elastic, ca = point(pa) if at_pa is None else at_pa
    isfinite, inf = math.isfinite, math.inf
    for _ in range(DROP_PASSES if tube is not None else 1):
        if tube is None:
            target = x
        else:
            drop_factor, flow, leak = tube
            target = x - drop_factor * ((ca * flow + c1 * leak) / (c1 + ca))
        # Newton from pa, its point known
        p, p_elastic, p_compliance, low, high = pa, elastic, ca, -inf, inf
        for _ in range(NEWTON_ITERATIONS):
            residual = c1 * p + p_elastic - target
            if residual == 0.0:
                new, at_new = p, (p_elastic, p_compliance)
                break
            if residual < 0.0:
                low = p
            else:
                high = p
            candidate = p - residual / (c1 + p_compliance)
            if candidate <= low or candidate >= high or not isfinite(candidate):
                # Newton leaving the bracket (the tanh flattens far out): bisect, or expand
                if isfinite(low) and isfinite(high):
                    candidate = 0.5 * (low + high)
                elif isfinite(low):
                    candidate = 2 * abs(low) + 1
                else:
                    candidate = -2 * abs(high) - 1
            if abs(candidate - p) <= NEWTON_TOLERANCE_KPA * (1 + abs(p)):
                new, at_new = candidate, None
                break
            p = candidate
            p_elastic, p_compliance = point(p)
        else:
            raise SimulationError("cavity pressure did not converge (volume beyond the cavity's "
                                  "range?)")
        if tube is None or abs(new - pa) <= DROP_TOLERANCE_KPA * (1.0 + abs(pa)):
            return new
        pa = new
        elastic, ca = point(pa) if at_new is None else at_new
    return pa
