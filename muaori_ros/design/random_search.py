"""Uniform random designs at each n: the floor any search must beat for the same budget."""
from __future__ import annotations

import numpy as np

from .evaluation import N_CHOICES, Evaluator
from .result import MAX_MODULES, MAX_SEED, SearchLog, SearchResult, check_int

BATCH = 4096
MAX_BUDGET = 100_000_000


def random_search(evaluator: Evaluator, n_values, budget_per_n: int, seed: int = 0,
                  progress=None) -> SearchResult:
    n_values = [check_int("n", n, 1, MAX_MODULES) for n in n_values]
    budget_per_n = check_int("random budget per n", budget_per_n, 1, MAX_BUDGET)
    seed = check_int("seed", seed, 0, MAX_SEED)
    log = SearchLog(evaluator, "random", {"n_values": n_values, "budget_per_n": budget_per_n,
                                          "seed": seed}, progress)
    rng = np.random.default_rng(seed)
    for n in n_values:
        remaining = budget_per_n
        while remaining:
            batch = rng.integers(0, N_CHOICES, size=(min(BATCH, remaining), n))
            scores = evaluator.evaluate(batch)
            best = int(np.argmin(scores))
            log.offer(scores[best], batch[best])
            remaining -= len(batch)
        log.say(f"n = {n} psi = {log.per_n[n].psi:.4f}")
    return log.result()
