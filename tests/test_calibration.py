"""Self-calibration on generated logs: each event one observation, an honest standard error."""
import numpy as np
import pytest
import yaml

from muaori_ros.estimation.belief import Belief
from muaori_ros.estimation.calibration import calibrate, fit_thresholds, write_calibrated_library
from muaori_ros.estimation.detector import Snap
from muaori_ros.model.actuator import Actuator, load_actuator
from muaori_ros.model.library import load_library, parse_library
from tests.estimation_logs import Leg, replayed, short_log

CYCLE = [Leg(60.0, 40.0), Leg(-60.0, -33.0), Leg(60.0, 0.0)]


@pytest.fixture(scope="module")
def logs():
    """Four one-cycle logs of paper_3unit (Delta 3 once, Delta 4 twice a direction), each with
    its own units, half from each generator; their evidence, replayed once."""
    out = []
    for seed in range(4):
        actuator, log = short_log("paper_3unit", CYCLE, ("sweep", "rig")[seed % 2], seed=10 + seed,
                                  hz=25.0)
        out.append((log, replayed(actuator, log).estimator.evidence))
    return out


def truth(logs, delta, side):
    return float(np.mean([u.plus_kpa if side == "plus" else u.minus_kpa
                          for log, _ in logs for u in log.units if u.delta_mm == delta]))


def test_calibrated_thresholds_recover_the_units_and_two_standard_errors_cover_the_truth(logs):
    actuator = load_actuator("paper_3unit")
    fitted, _ = calibrate(actuator, [(evidence, 0) for _, evidence in logs])
    covered = []
    for delta in (3, 4):
        for side in ("plus", "minus"):
            estimate = fitted[delta][side]
            assert estimate.n == (4 if delta == 3 else 8), (delta, side)
            covered.append(abs(estimate.mean_kpa - truth(logs, delta, side))
                           <= 2 * estimate.standard_error_kpa)
    assert fitted[4]["plus"].writable
    assert all(covered)


def test_a_library_that_is_off_by_two_sigma_is_corrected(logs, library_data, tmp_path):
    for name in ("3", "4"):
        thresholds = library_data["module_types"][name]["thresholds_kpa"]
        thresholds["plus"]["mean"] += 2 * thresholds["plus"]["spread"]
        thresholds["minus"]["mean"] -= 2 * thresholds["minus"]["spread"]
    path = tmp_path / "wrong.yaml"
    path.write_text(yaml.safe_dump(library_data))
    wrong = Actuator(load_actuator("paper_3unit").design, load_library(path))
    fitted, _ = calibrate(wrong, [(evidence, 0) for _, evidence in logs])
    for delta in (3, 4):
        assert abs(fitted[delta]["plus"].mean_kpa - truth(logs, delta, "plus")) < 0.5


def test_the_written_library_loads_with_calibrated_tags_and_counts(logs, library, tmp_path):
    actuator = load_actuator("paper_3unit")
    fitted, _ = calibrate(actuator, [(evidence, 0) for _, evidence in logs])
    out = write_calibrated_library(library, fitted, tmp_path / "calibrated.yaml")
    calibrated = load_library(out)
    plus = calibrated.module_type(4).p_plus
    assert plus.source == "calibrated" and plus.n == 8
    assert plus.mean_kpa == pytest.approx(fitted[4]["plus"].mean_kpa, abs=1e-3)
    assert calibrated.module_type(2).p_plus.source != "calibrated"     # not in the design
    assert calibrated.sources["geometry.edge_mm"] == "paper"


def _snap(pressure, observed=True):
    return Snap(index=0, t_s=0.0, volume_ml=0.0, direction="+", pressure_before_kpa=pressure,
                pressure_after_kpa=pressure - 2.0, sensor_pressure_kpa=pressure, step_kpa=-2.0,
                z=20.0, confidence=1.0, slope_kpa_per_ml=1.0, flow_ml_min=10.0,
                pressure_observed=observed)


def test_an_event_is_one_observation_however_many_units_let_go_in_it():
    groups = Belief.for_actuator(load_actuator("paper_3unit")).groups
    run = [(_snap(35.2), 1, 2), (_snap(34.8), 1, 1), (_snap(36.0), 1, 1),
           (_snap(20.0, observed=False), 1, 1), (_snap(30.0), None, 0)]
    fitted = fit_thresholds(groups, [run])[4]["plus"]
    assert fitted.n == 3 and fitted.mean_kpa == pytest.approx(35.333, abs=1e-3)


def test_the_standard_error_of_few_observations_is_widened_by_students_t():
    groups = Belief.for_actuator(load_actuator("paper_3unit")).groups
    three = fit_thresholds(groups, [[(_snap(p), 1, 1) for p in (34.0, 35.0, 36.0)]])[4]["plus"]
    # sd 1, n 3: sqrt(1/3) times t(0.975, 2) / 1.96 = 2.2, with the measurement's 0.05 floor
    assert three.standard_error_kpa == pytest.approx(np.hypot(4.303 / 1.96 / np.sqrt(3), 0.05), rel=1e-3)


def test_the_loader_refuses_a_bad_observation_count(library_data):
    library_data["module_types"]["2"]["thresholds_kpa"]["plus"].update(n=0, source="calibrated")
    with pytest.raises(Exception, match=r"thresholds_kpa\.plus\.n: must be a whole number >= 1"):
        parse_library(library_data)
