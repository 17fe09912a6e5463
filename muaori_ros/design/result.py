"""What every search returns, and the bookkeeping they share (per-n bests, trace, timing)."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import SearchError
from ..model.design import Design
from ..model.design_space import design_from_indices
from .evaluation import Evaluator

# The model ignores gravity; the paper stops at 15 modules. Twice that is still a chain the
# kinematics handles exactly, and beyond it a design is no longer something one would build.
MAX_MODULES = 30
MAX_SEED = 2 ** 63 - 1      # numpy seeds are integers >= 0; any 64-bit one will do


@dataclass(frozen=True)
class BestAtN:
    """The best design a search found with n modules."""

    n: int
    psi: float
    design: Design
    indices: tuple[int, ...]
    evaluations: int          # evaluations spent by the search up to this point
    seconds: float


@dataclass
class SearchResult:
    method: str
    objective: str
    design: Design
    n: int
    psi: float
    evaluations: int
    seconds: float
    per_n: list[BestAtN]
    trace: list[tuple[float, int, float]]    # (seconds, evaluations, best psi so far)
    settings: dict = field(default_factory=dict)

    @property
    def indices(self) -> tuple[int, ...]:
        return next(b.indices for b in self.per_n if b.n == self.n)

    def to_dict(self) -> dict:
        return {"method": self.method, "objective": self.objective, "design": str(self.design),
                "n": self.n, "psi": self.psi, "evaluations": self.evaluations,
                "seconds": self.seconds,
                "per_n": [{"n": b.n, "psi": b.psi, "design": str(b.design),
                           "evaluations": b.evaluations, "seconds": b.seconds} for b in self.per_n],
                "trace": [{"seconds": s, "evaluations": e, "psi": p} for s, e, p in self.trace],
                "settings": self.settings}


class SearchLog:
    """Collects a search's per-n bests and its best-so-far trace against time and evaluations."""

    def __init__(self, evaluator: Evaluator, method: str, settings: dict, progress=None):
        self.evaluator = evaluator
        self.method = method
        self.settings = settings
        self.progress = progress
        self.start = time.perf_counter()
        self.first_evaluation = evaluator.evaluations
        self.per_n: dict[int, BestAtN] = {}
        self.trace: list[tuple[float, int, float]] = []
        self.best = np.inf

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    @property
    def evaluations(self) -> int:
        return self.evaluator.evaluations - self.first_evaluation

    def offer(self, psi: float, indices) -> None:
        """A candidate design: kept as the best of its n if it beats the one held (ties: first)."""
        indices = tuple(int(i) for i in indices)
        n = len(indices)
        held = self.per_n.get(n)
        if held is None or psi < held.psi:
            self.per_n[n] = BestAtN(n, float(psi), design_from_indices(indices), indices,
                                    self.evaluations, self.elapsed)
        if psi < self.best:      # the trace keeps improvements only (and the end, below)
            self.best = float(psi)
            self.trace.append((self.elapsed, self.evaluations, self.best))

    def say(self, message: str) -> None:
        if self.progress is not None:
            self.progress(f"{self.method}: {message} ({self.evaluations:,} evaluations, "
                          f"{self.elapsed:.1f} s)")

    def result(self) -> SearchResult:
        if not self.per_n:
            raise SearchError(f"{self.method}: the search evaluated no design")
        per_n = [self.per_n[n] for n in sorted(self.per_n)]
        best = min(per_n, key=lambda b: (b.psi, b.n))     # ties: the shorter actuator
        self.trace.append((self.elapsed, self.evaluations, self.best))
        return SearchResult(self.method, self.evaluator.objective.name, best.design, best.n,
                            best.psi, self.evaluations, self.elapsed, per_n, self.trace,
                            self.settings)


def check_int(name: str, value, low: int, high: int, why: str = "") -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise SearchError(f"{name} must be an integer in {low}..{high}{why}, got {value!r}")
    return int(value)


def check_lengths(n_u: int, n_max: int) -> tuple[int, int]:
    n_u = check_int("n_u", n_u, 1, 3, " (a super-cell of 4 modules has 38^4 = 2,085,136 choices)")
    n_max = check_int("n_max", n_max, n_u, MAX_MODULES, f" (at least n_u = {n_u})")
    return n_u, n_max
