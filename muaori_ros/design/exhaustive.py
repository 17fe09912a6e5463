"""Every design of n <= 4 modules (38^4 = 2,085,136 at n = 4): the reference the others are held to.

Enumerated as all prefixes of n - 3 modules times every 3-module super-cell, through the
same cached tables as the greedy search, so n = 4 costs 38 of its steps.
"""
from __future__ import annotations

import numpy as np

from ..model.design_space import all_designs
from .evaluation import MAX_CELL_LENGTH, Evaluator
from .result import SearchLog, SearchResult, check_int

MAX_EXHAUSTIVE_MODULES = 4


def exhaustive_search(evaluator: Evaluator, n_max: int = 4, progress=None) -> SearchResult:
    n_max = check_int("n_max", n_max, 1, MAX_EXHAUSTIVE_MODULES,
                      " for exhaustive search (38^5 = 79 million designs)")
    log = SearchLog(evaluator, "exhaustive", {"n_max": n_max}, progress)
    for n in range(1, n_max + 1):
        length = min(n, MAX_CELL_LENGTH)
        prefixes = all_designs(n - length) if n > length else np.empty((1, 0), dtype=np.int64)
        cells = all_designs(length)
        for prefix in prefixes:
            scores = evaluator.extensions(prefix, length)
            best = int(np.argmin(scores))
            log.offer(scores[best], np.concatenate([prefix, cells[best]]))
        log.say(f"n = {n} done")
    return log.result()
