"""The searches: evaluation counts, greedy = beam width 1, exhaustive is the floor, Psi is honest."""
import numpy as np
import pytest

from muaori_ros.design.genetic import GeneticSettings
from muaori_ros.design.search import describe_result, make_evaluator, reach_bound_mm, run_search
from muaori_ros.errors import SearchError
from muaori_ros.model.design_space import all_designs

TWO_TARGETS = [[30.0, 10.0, 60.0], [-20.0, 25.0, 55.0]]
THREE_TARGETS = [[25.0, -15.0, 95.0], [-30.0, 20.0, 80.0], [5.0, 40.0, 70.0]]
SMALL_GA = GeneticSettings(population=20, max_generations=15, stall_generations=5)


def psi_evaluator(library, targets=TWO_TARGETS, objective="psi"):
    return make_evaluator(library, objective, targets)


def naive_greedy(evaluator, n_u, n_max):
    """Algorithm 1 written out on whole designs composed from scratch (no cached tables)."""
    prefix, per_n = np.empty(0, dtype=int), []
    for _ in range(n_max // n_u):
        cells = all_designs(n_u)
        designs = np.hstack([np.tile(prefix, (len(cells), 1)), cells])
        scores = evaluator.evaluate(designs)
        prefix = designs[int(np.argmin(scores))]
        per_n.append((len(prefix), float(scores.min()), tuple(prefix)))
    return per_n


def test_paper_greedy_run_performs_5_x_38_cubed_evaluations(library):
    result = run_search(psi_evaluator(library, THREE_TARGETS), "greedy", n_u=3, n_max=15)
    assert result.evaluations == 5 * 38 ** 3 == 274_360
    assert [b.n for b in result.per_n] == [3, 6, 9, 12, 15]
    assert result.psi == min(b.psi for b in result.per_n)


@pytest.mark.parametrize("n_u, n_max", [(1, 4), (2, 6)])
def test_greedy_equals_algorithm_1_on_whole_designs(library, n_u, n_max):
    result = run_search(psi_evaluator(library), "greedy", n_u=n_u, n_max=n_max)
    reference = naive_greedy(psi_evaluator(library), n_u, n_max)
    assert [(b.n, b.indices) for b in result.per_n] == [(n, d) for n, _, d in reference]
    np.testing.assert_allclose([b.psi for b in result.per_n], [p for _, p, _ in reference],
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize("targets", [TWO_TARGETS, THREE_TARGETS, [[0.0, 0.0, 200.0]]])
@pytest.mark.parametrize("n_u", [1, 2])
def test_beam_width_one_returns_exactly_the_greedy_design(library, targets, n_u):
    greedy = run_search(psi_evaluator(library, targets), "greedy", n_u=n_u, n_max=8)
    beam = run_search(psi_evaluator(library, targets), "beam", n_u=n_u, n_max=8, beam_width=1)
    assert beam.design == greedy.design and beam.n == greedy.n and beam.psi == greedy.psi
    assert [(b.indices, b.psi) for b in beam.per_n] == [(b.indices, b.psi) for b in greedy.per_n]
    assert beam.evaluations == greedy.evaluations


def test_a_wider_beam_scores_more_and_is_no_worse_on_its_first_two_steps(library):
    greedy = run_search(psi_evaluator(library, THREE_TARGETS), "greedy", n_u=1, n_max=6)
    beam = run_search(psi_evaluator(library, THREE_TARGETS), "beam", n_u=1, n_max=6, beam_width=5)
    assert beam.evaluations == 38 + 5 * 38 * 5
    for b, g in zip(beam.per_n[:2], greedy.per_n[:2]):
        assert b.psi <= g.psi


@pytest.mark.parametrize("targets", [TWO_TARGETS, THREE_TARGETS])
def test_exhaustive_search_is_no_worse_than_any_other_method(library, targets):
    exhaustive = run_search(psi_evaluator(library, targets), "exhaustive", n_max=3)
    assert exhaustive.evaluations == 38 + 38 ** 2 + 38 ** 3
    best_at = {b.n: b.psi for b in exhaustive.per_n}
    others = [run_search(psi_evaluator(library, targets), "greedy", n_u=1, n_max=3),
              run_search(psi_evaluator(library, targets), "beam", n_u=1, n_max=3, beam_width=3),
              run_search(psi_evaluator(library, targets), "greedy", n_u=3, n_max=3),
              run_search(psi_evaluator(library, targets), "ga", n_u=1, n_max=3, genetic=SMALL_GA),
              run_search(psi_evaluator(library, targets), "random", n_u=1, n_max=3,
                         budget_per_n=500)]
    for other in others:
        for b in other.per_n:
            assert best_at[b.n] <= b.psi + 1e-12, (other.method, b.n)
    # n = 1..3 is all of 38^3 at n = 3: the single super-cell greedy step is exhaustive there
    assert others[2].per_n[0].psi == pytest.approx(best_at[3], abs=1e-12)


def test_exhaustive_two_module_minimum_is_the_minimum_over_every_design(library):
    evaluator = psi_evaluator(library)
    result = run_search(evaluator, "exhaustive", n_max=2)
    scores = psi_evaluator(library).evaluate(all_designs(2))
    assert result.per_n[1].psi == pytest.approx(scores.min(), abs=1e-12)
    assert result.per_n[1].indices == tuple(all_designs(2)[int(np.argmin(scores))])


@pytest.mark.parametrize("objective, targets", [("psi", THREE_TARGETS), ("ordered", THREE_TARGETS),
                                                ("theta", None), ("deployment", None)])
@pytest.mark.parametrize("method, options", [
    ("greedy", {"n_u": 2, "n_max": 6}), ("beam", {"n_u": 1, "n_max": 4, "beam_width": 3}),
    ("ga", {"n_u": 2, "n_max": 4, "genetic": SMALL_GA}),
    ("random", {"n_u": 3, "n_max": 6, "budget_per_n": 300}), ("exhaustive", {"n_max": 2})])
def test_reported_psi_equals_a_fresh_scalar_evaluation(library, objective, targets, method, options):
    evaluator = make_evaluator(library, objective, targets)
    result = run_search(evaluator, method, **options)
    for best in result.per_n:
        assert best.psi == pytest.approx(evaluator.fresh_score(best.indices), abs=1e-9)
    assert describe_result(result, evaluator)["psi_scalar_check"] == pytest.approx(result.psi, abs=1e-9)


def test_lean_search_reaches_the_papers_vacuum_leans(library):
    """The paper: best vacuum leans about 40 deg for n = 2 and about 50 deg for n = 3."""
    result = run_search(make_evaluator(library, "theta"), "exhaustive", n_max=3)
    leans = {b.n: -b.psi for b in result.per_n}
    assert leans[2] == pytest.approx(40, abs=2) and leans[3] == pytest.approx(50, abs=2)
    assert result.n == 3


@pytest.mark.parametrize("method", ["ga", "random"])
def test_seeded_searches_are_reproducible(library, method):
    runs = [run_search(psi_evaluator(library), method, n_u=2, n_max=4, seed=seed,
                       genetic=SMALL_GA, budget_per_n=400) for seed in (11, 11, 12)]
    assert [b.indices for b in runs[0].per_n] == [b.indices for b in runs[1].per_n]
    assert [b.psi for b in runs[0].per_n] == [b.psi for b in runs[1].per_n]
    assert runs[0].evaluations == runs[1].evaluations
    assert [t[1:] for t in runs[0].trace] == [t[1:] for t in runs[1].trace]
    assert [t[1:] for t in runs[0].trace] != [t[1:] for t in runs[2].trace]


def test_random_search_spends_its_budget_exactly(library):
    result = run_search(psi_evaluator(library), "random", n_u=2, n_max=6, budget_per_n=5000)
    assert result.evaluations == 3 * 5000 and [b.n for b in result.per_n] == [2, 4, 6]


def test_genetic_search_counts_initial_population_and_children(library):
    settings = GeneticSettings(population=20, max_generations=7, stall_generations=100)
    result = run_search(psi_evaluator(library), "ga", n_u=3, n_max=3, genetic=settings)
    assert result.evaluations == 20 + 7 * (20 - 1)          # elite: ceil(5 % of 20) = 1


def test_genetic_search_stops_when_it_stalls(library):
    settings = GeneticSettings(population=20, max_generations=10_000, stall_generations=3)
    result = run_search(psi_evaluator(library), "ga", n_u=1, n_max=1, genetic=settings)
    assert result.evaluations < 20 + 200 * 19       # 38 designs: it stalls long before the cap


def test_far_targets_are_flagged_out_of_reach_and_still_answered(library):
    evaluator = psi_evaluator(library, [[0.0, 0.0, 60.0], [5e5, 0.0, 0.0]])
    result = run_search(evaluator, "greedy", n_u=2, n_max=6)
    report = describe_result(result, evaluator)
    assert report["out_of_reach"] == [1] and report["reachable"] is False
    assert report["reach_bound_mm"] == pytest.approx(6 * (24 + 3.0))
    near = describe_result(run_search(psi_evaluator(library), "greedy", n_u=2, n_max=6),
                           psi_evaluator(library))
    assert near["out_of_reach"] == [] and near["reachable"] is True


def test_no_tip_lies_beyond_the_reach_bound(library):
    evaluator = make_evaluator(library, "deployment")
    result = run_search(evaluator, "exhaustive", n_max=2)
    for best in result.per_n:
        assert -best.psi * 24.0 <= reach_bound_mm(library, best.n)


@pytest.mark.parametrize("method, options, message", [
    ("greedy", {"n_u": 4}, "n_u must be an integer in 1..3"),
    ("greedy", {"n_u": 3, "n_max": 2}, "n_max must be an integer in 3..30"),
    ("beam", {"beam_width": 0}, "beam width"),
    ("exhaustive", {"n_max": 5}, "79 million"),
    ("random", {"budget_per_n": 0}, "budget"),
    ("ga", {"genetic": GeneticSettings(population=2)}, "population"),
    ("simulated-annealing", {}, "method must be one of"),
])
def test_bad_search_settings_are_rejected(library, method, options, message):
    with pytest.raises(SearchError, match=message):
        run_search(psi_evaluator(library), method, **options)


@pytest.mark.parametrize("objective", ["psi", "ordered"])
def test_continuous_configurations_search_reports_honest_psi_no_worse_than_discrete(library, objective):
    discrete = run_search(make_evaluator(library, objective, THREE_TARGETS), "exhaustive", n_max=2)
    evaluator = make_evaluator(library, objective, THREE_TARGETS, "continuous", samples_per_state=5)
    continuous = run_search(evaluator, "exhaustive", n_max=2)
    for best, coarse in zip(continuous.per_n, discrete.per_n):
        assert best.psi == pytest.approx(evaluator.fresh_score(best.indices), abs=1e-9)
        assert best.psi <= coarse.psi + 1e-12
