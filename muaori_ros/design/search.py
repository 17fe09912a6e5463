"""One entry point for every search: build the evaluator, run a method, describe the answer."""
from __future__ import annotations

import numpy as np

from ..errors import SearchError
from ..model.design_space import DesignSpace, signature_of
from ..model.library import ModuleLibrary
from .configurations import configuration_set
from .evaluation import N_CHOICES, Evaluator
from .exhaustive import MAX_EXHAUSTIVE_MODULES, exhaustive_search
from .genetic import GeneticSettings, genetic_search
from .objectives import TargetError, make_objective
from .random_search import random_search
from .result import SearchResult, check_lengths
from .stacking import beam_search, greedy_search

METHODS = ("greedy", "beam", "ga", "random", "exhaustive")


def make_evaluator(library: ModuleLibrary, objective: str = "psi", targets_mm=None,
                   configurations: str = "discrete", samples_per_state: int = 9) -> Evaluator:
    space = DesignSpace(library, configuration_set(configurations, library, samples_per_state))
    return Evaluator(space, make_objective(objective, library.height_mm, targets_mm))


def run_search(evaluator: Evaluator, method: str = "greedy", n_u: int = 3, n_max: int | None = None,
               beam_width: int = 4, seed: int = 0, genetic: GeneticSettings = GeneticSettings(),
               budget_per_n: int | None = None, progress=None) -> SearchResult:
    """Run `method`. GA and random search run at the same n as the stacking searches
    (n_u, 2 n_u, ... <= n_max); random search spends the greedy search's budget by default."""
    if method not in METHODS:
        raise SearchError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if method == "exhaustive":
        return exhaustive_search(evaluator, MAX_EXHAUSTIVE_MODULES if n_max is None else n_max,
                                 progress)
    n_u, n_max = check_lengths(n_u, 15 if n_max is None else n_max)
    if method == "greedy":
        return greedy_search(evaluator, n_u, n_max, progress)
    if method == "beam":
        return beam_search(evaluator, n_u, n_max, beam_width, progress)
    n_values = list(range(n_u, n_max + 1, n_u))
    if method == "ga":
        return genetic_search(evaluator, n_values, genetic, seed, progress)
    budget = N_CHOICES ** n_u if budget_per_n is None else budget_per_n
    return random_search(evaluator, n_values, budget, seed, progress)


def reach_bound_mm(library: ModuleLibrary, n_modules: int) -> float:
    """No tip of n modules lies farther from the base than this.

    A module's top centroid is its straight tip (h + u_z on the axis) turned by theta about
    the hinge at distance a from the axis; for theta below atan((h + u_z) / a) (about 45 deg,
    far above theta_max) that turn only brings it closer to the bottom centroid, so each
    module adds at most h + max u_z, and the triangle inequality does the rest.
    """
    u_max = max(k.u_z_mm for t in library.types.values() for k in t.keys.values())
    return n_modules * (library.height_mm + max(u_max, 0.0))


def describe_result(result: SearchResult, evaluator: Evaluator) -> dict:
    """The result as plain data, with the configuration behind each term of Psi, a fresh
    scalar-path check of Psi, and the targets no design of up to n_max modules can reach."""
    document = result.to_dict()
    indices = np.array(result.indices, dtype=np.int64)
    actuator = evaluator.actuator(indices)
    diagram = actuator.diagram
    points = tuple(evaluator.space.configurations(diagram))
    tips = np.array([actuator.pose(p.state, p.pressure_kpa).tip_mm for p in points])
    context = evaluator.context(int(signature_of(indices[None])[0]))
    chosen = evaluator.objective.best_configurations(tips.T, context)
    objective = evaluator.objective
    matches = []
    for k, c in enumerate(chosen):
        point = points[c]
        entry = {"state": diagram.label(point.state), "kind": point.kind,
                 "pressure_kpa": point.pressure_kpa, "tip_mm": tips[c]}
        if isinstance(objective, TargetError):
            entry["target_mm"] = objective.targets_mm[k]
            entry["distance_mm"] = float(np.linalg.norm(tips[c] - objective.targets_mm[k]))
        matches.append(entry)
    document["matches"] = matches
    document["psi_scalar_check"] = evaluator.fresh_score(indices)
    n_max = max(b.n for b in result.per_n)
    document["reach_bound_mm"] = reach_bound_mm(evaluator.space.library, n_max)
    if isinstance(objective, TargetError):
        far = [i for i, t in enumerate(objective.targets_mm)
               if np.linalg.norm(t) > document["reach_bound_mm"]]
        document["targets_mm"] = objective.targets_mm
        document["out_of_reach"] = far
        document["reachable"] = not far
    return document
