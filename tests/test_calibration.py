"""Self-calibration on the simulator: fitted thresholds recover the plant's own units."""
import numpy as np
import pytest
import yaml

from muaori_ros.estimation.calibration import calibrate, write_calibrated_library
from muaori_ros.estimation.estimator import run_estimator
from muaori_ros.model.actuator import Actuator
from muaori_ros.model.library import load_library, parse_library
from tests.sim_traces import THREE_GROUPS_TWO_UNITS_EACH, simulate
from tests.test_snap_detector import config_for


@pytest.fixture(scope="module")
def two_cycles():
    trace = simulate(THREE_GROUPS_TWO_UNITS_EACH, seed=5, cycles=2, rate=20.0, rate_changes=False)
    # The detector does not use the library: run it once, replay its evidence per library.
    trace.evidence = run_estimator(trace.actuator, trace.t_s, trace.volume_ml, trace.pressure_kpa,
                                   config_for(trace)).evidence
    return trace


def true_thresholds(trace):
    """Per Delta: the plant's own per-unit (p+, p-) draws."""
    out = {}
    for delta, (plus, minus) in zip(trace.plant.delta_mm, trace.plant.thresholds_kpa):
        out.setdefault(delta, {"plus": [], "minus": []})
        out[delta]["plus"].append(plus)
        out[delta]["minus"].append(minus)
    return out


def fit(trace, actuator):
    fitted, _ = calibrate(actuator, [(trace.evidence, 0)])
    return fitted


def check_recovered(fitted, trace, library):
    truth = true_thresholds(trace)
    for delta, sides in fitted.items():
        module_type = library.module_type(delta)
        for side, spread in (("plus", module_type.p_plus.spread_kpa),
                             ("minus", module_type.p_minus.spread_kpa)):
            estimate = sides[side]
            assert estimate.n == 4, (delta, side)        # 2 units x 2 cycles
            assert abs(estimate.mean_kpa - np.mean(truth[delta][side])) < spread, (delta, side)
            assert 0 < estimate.std_kpa < 3 * spread


def test_calibrated_thresholds_recover_the_simulators_units_within_their_spread(two_cycles, library):
    check_recovered(fit(two_cycles, two_cycles.actuator), two_cycles, library)


def test_a_library_that_is_off_by_two_sigma_is_corrected(two_cycles, library, library_data, tmp_path):
    for name in ("2", "3", "4"):
        thresholds = library_data["module_types"][name]["thresholds_kpa"]
        thresholds["plus"]["mean"] += 2 * thresholds["plus"]["spread"]
        thresholds["minus"]["mean"] -= 2 * thresholds["minus"]["spread"]
    path = tmp_path / "wrong.yaml"
    path.write_text(yaml.safe_dump(library_data))
    wrong = load_library(path)
    fitted = fit(two_cycles, Actuator(two_cycles.actuator.design, wrong))
    check_recovered(fitted, two_cycles, library)


def test_the_written_library_loads_with_calibrated_tags_and_counts(two_cycles, library, tmp_path):
    fitted = fit(two_cycles, two_cycles.actuator)
    out = write_calibrated_library(library, fitted, tmp_path / "calibrated.yaml")
    calibrated = load_library(out)
    for delta in (2, 3, 4):
        plus = calibrated.module_type(delta).p_plus
        assert plus.source == "calibrated" and plus.n == 4
        assert plus.mean_kpa == pytest.approx(fitted[delta]["plus"].mean_kpa, abs=1e-3)
    assert calibrated.module_type(3).keys == library.module_type(3).keys
    assert calibrated.sources["geometry.edge_mm"] == "paper"


def test_the_loader_refuses_a_bad_observation_count(library_data):
    library_data["module_types"]["2"]["thresholds_kpa"]["plus"].update(n=0, source="calibrated")
    with pytest.raises(Exception, match=r"thresholds_kpa\.plus\.n: must be a whole number >= 1"):
        parse_library(library_data)



def test_an_event_that_was_a_false_alarm_in_hindsight_is_no_observation():
    # paper_3unit on the simulator, its sensor reading 0.8 kPa lower from between the first
    # two outward snaps on (a fitting slipping, say): the detector reports that drop, the
    # belief takes it for Delta 4 live and for a false alarm once both Delta 4 units have
    # snapped after it. The fit must rest on the two real snaps only.
    trace = simulate("[4\\\\2;3//6;4\\\\2]", seed=1, cycles=1, rate=10.0, rate_changes=False)
    first, second = sorted(s.t_s for s in trace.snaps if s.direction == "+")[:2]
    pressure = trace.pressure_kpa - np.where(trace.t_s >= 0.5 * (first + second), 0.8, 0.0)
    estimator = run_estimator(trace.actuator, trace.t_s, trace.volume_ml, pressure, config_for(trace))
    assert [e.units_in_hindsight for e in estimator.events if e.snap.direction == "+"] == [1, 0, 1, 1]
    fitted, _ = calibrate(trace.actuator, [(estimator.evidence, 0)])
    assert fitted[4]["plus"].n == 2
