"""The paper's greedy best-first search over super-cells, and the beam search that widens it.

Both stack super-cells of n_u modules: each step scores every one of the 38^n_u super-cells
on top of each kept design and keeps the best `width` (the greedy search keeps one, the
paper's Algorithm 1; so beam width 1 *is* the greedy search, tie-breaking included: the
first candidate in prefix order, then all_designs order). The best design at every n = n_u,
2 n_u, ... <= n_max is reported, and the best n chosen.
"""
from __future__ import annotations

import numpy as np

from ..model.design_space import all_designs
from .evaluation import Evaluator
from .result import SearchLog, SearchResult, check_int, check_lengths

MAX_BEAM_WIDTH = 256


def beam_search(evaluator: Evaluator, n_u: int = 3, n_max: int = 15, width: int = 4,
                progress=None, method: str = "beam") -> SearchResult:
    n_u, n_max = check_lengths(n_u, n_max)
    width = check_int("beam width", width, 1, MAX_BEAM_WIDTH)
    log = SearchLog(evaluator, method, {"n_u": n_u, "n_max": n_max, "beam_width": width}, progress)
    cells = all_designs(n_u)
    kept = [np.empty(0, dtype=np.int64)]
    steps = n_max // n_u
    for step in range(1, steps + 1):
        scores = np.concatenate([evaluator.extensions(prefix, n_u) for prefix in kept])
        if width == 1:
            chosen = [int(np.argmin(scores))]
        else:  # stable: equal scores keep prefix order, then cell order, as greedy does
            chosen = np.argsort(scores, kind="stable")[:width]
        kept = [np.concatenate([kept[i // len(cells)], cells[i % len(cells)]]) for i in chosen]
        log.offer(scores[chosen[0]], kept[0])
        log.say(f"n = {step * n_u} ({step}/{steps}) psi = {scores[chosen[0]]:.4f}")
    return log.result()


def greedy_search(evaluator: Evaluator, n_u: int = 3, n_max: int = 15, progress=None) -> SearchResult:
    """The paper's Algorithm 1 (S4): keep the best super-cell, stack the next best on it."""
    result = beam_search(evaluator, n_u, n_max, width=1, progress=progress, method="greedy")
    del result.settings["beam_width"]
    return result
