"""An integer genetic algorithm, the paper's baseline (S4: Matlab `ga`, population 200,
at most 1000 generations, stop after 500 generations without improvement), one run per n.

A genome is one choice index (0..37) per module. Each generation keeps the elite (5 % as
Matlab's default), and fills the rest with children of tournament-selected parents: 80 %
by uniform crossover (Matlab's default fraction and its scattered crossover), the rest by
mutation, which resets each gene with probability 1/n to a different choice (at least one).
Elites keep their scores; only children are evaluated.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .evaluation import N_CHOICES, Evaluator
from .result import MAX_MODULES, MAX_SEED, SearchLog, SearchResult, check_int


@dataclass(frozen=True)
class GeneticSettings:
    population: int = 200            # paper
    max_generations: int = 1000      # paper
    stall_generations: int = 500     # paper
    elite_fraction: float = 0.05     # Matlab default
    crossover_fraction: float = 0.8  # Matlab default
    tournament_size: int = 2

    def check(self) -> "GeneticSettings":
        check_int("population", self.population, 4, 100_000)
        check_int("generations", self.max_generations, 0, 1_000_000)
        check_int("stall generations", self.stall_generations, 1, 1_000_000)
        check_int("tournament size", self.tournament_size, 1, self.population)
        return self


def _tournament(rng, scores, count, size) -> np.ndarray:
    entrants = rng.integers(0, len(scores), size=(count, size))
    return entrants[np.arange(count), np.argmin(scores[entrants], axis=1)]


def _children(rng, population, scores, settings: GeneticSettings, count: int) -> np.ndarray:
    n = population.shape[1]
    n_cross = round(settings.crossover_fraction * count)
    mothers = population[_tournament(rng, scores, n_cross, settings.tournament_size)]
    fathers = population[_tournament(rng, scores, n_cross, settings.tournament_size)]
    crossed = np.where(rng.random((n_cross, n)) < 0.5, mothers, fathers)
    mutants = population[_tournament(rng, scores, count - n_cross, settings.tournament_size)].copy()
    reset = rng.random(mutants.shape) < 1.0 / n
    reset[np.arange(len(mutants)), rng.integers(0, n, size=len(mutants))] = True
    # adding 1..37 modulo 38 moves a gene to a different choice, uniformly
    shift = rng.integers(1, N_CHOICES, size=mutants.shape)
    mutants = np.where(reset, (mutants + shift) % N_CHOICES, mutants)
    return np.vstack([crossed, mutants])


def genetic_search(evaluator: Evaluator, n_values, settings: GeneticSettings = GeneticSettings(),
                   seed: int = 0, progress=None) -> SearchResult:
    settings = settings.check()
    n_values = [check_int("n", n, 1, MAX_MODULES) for n in n_values]
    seed = check_int("seed", seed, 0, MAX_SEED)
    log = SearchLog(evaluator, "ga", {**asdict(settings), "n_values": n_values, "seed": seed},
                    progress)
    elite = max(1, math.ceil(settings.elite_fraction * settings.population))
    for n in n_values:
        rng = np.random.default_rng([seed, n])      # one stream per n: runs are independent
        population = rng.integers(0, N_CHOICES, size=(settings.population, n))
        scores = evaluator.evaluate(population)
        best = int(np.argmin(scores))
        log.offer(scores[best], population[best])
        stall = 0
        for generation in range(settings.max_generations):
            order = np.argsort(scores, kind="stable")
            kept = population[order[:elite]]
            children = _children(rng, population, scores, settings, settings.population - elite)
            child_scores = evaluator.evaluate(children)
            population = np.vstack([kept, children])
            scores = np.concatenate([scores[order[:elite]], child_scores])
            best_child = int(np.argmin(child_scores))
            improved = child_scores[best_child] < log.per_n[n].psi
            log.offer(child_scores[best_child], children[best_child])
            stall = 0 if improved else stall + 1
            if stall >= settings.stall_generations:
                break
        log.say(f"n = {n} psi = {log.per_n[n].psi:.4f} after {generation + 1} generations")
    return log.result()
