"""Characterisation's parts: the protocol against a real plant, the fits, the measured library,
the simulator's specimen draws and dry mounting (muaori_ros.characterise, sim_driver)."""
import copy
import math

import numpy as np
import pytest
import yaml

from muaori_ros.characterise.fits import combine_thresholds
from muaori_ros.characterise.protocol import Protocol, plan_for
from muaori_ros.estimation.calibration import ThresholdEstimate
from muaori_ros.errors import LibraryError
from muaori_ros.model.actuator import Actuator
from muaori_ros.model.design import load_design
from muaori_ros.model.library import parse_library
from sim_driver.batch import draw_batch_library, specimen_truth
from sim_driver.plant import Plant, PlantParameters

LIMITS = dict(pump_pressure_kpa=(-60.0, 60.0), pump_volume_ml=(-40.0, 90.0),
              sensor_range_kpa=(-103.4, 103.4))


def actuator(design, data):
    return Actuator(load_design(design), parse_library(data))


def drive(protocol, plant, period_s=0.05, t_end_s=3000.0):
    """The protocol on a plant, the plant's true snaps standing in for the estimator (its
    belief: the units out), until the protocol finishes. Returns the flows it commanded."""
    flows = []
    groups = plant.actuator.module_groups
    t = 0.0
    while not protocol.finished and t < t_end_s:
        t += period_s
        for snap in plant.advance(t):
            protocol.on_snap(snap.t_s, snap.direction, snap.pressure_kpa)
        state = int(sum(1 << g for g, b in zip(groups, plant.unit_states) if g >= 0 and b))
        protocol.on_belief(t, state, plant.cavity_pressure_kpa)
        protocol.on_pump(t, "stalled" if plant.stalled else "idle", plant.pumped_volume_ml)
        protocol.on_pressure(t, plant.sensor_pressure_kpa)
        flow = protocol.tick(t)
        if flow is not None:
            flows.append(flow)
            plant.set_flow(flow)
    return flows


def test_the_protocol_fills_then_turns_a_margin_past_each_snap_and_returns_to_rest(library_data):
    act = actuator("[3//1]", library_data)
    plant = Plant(act, PlantParameters(dry_start=True, mode="quasi-static", syringe_capacity_ml=100.0,
                                       syringe_fill_ml=100.0), seed=4)
    protocol = Protocol(plan_for(act, rate_ml_min=20.0, cycles=2, margin_kpa=3.0, fill="pump", **LIMITS))
    flows = drive(protocol, plant)
    assert protocol.phase == "done" and protocol.fault is None
    assert flows == [20.0, 0.0, -20.0, 0.0, 20.0, 0.0, -20.0, 0.0, 20.0, 0.0]
    legs = [leg for leg in protocol.legs if leg.phase in ("inflating", "deflating")]
    assert [leg.phase for leg in legs] == ["inflating", "deflating"] * 2
    (p_plus, p_minus), = plant.thresholds_kpa
    for leg in legs:
        snap = leg.snaps_kpa[-1]
        past = leg.pressure_end_kpa - snap if leg.phase == "inflating" else snap - leg.pressure_end_kpa
        assert past >= 3.0                    # a margin past the snap, on the sensor's reading
    assert [len(leg.snaps_kpa) for leg in legs] == [1, 1, 1, 1]
    # the fill: pumped until the pressure rose 2 kPa, a little past the 40 mL the cavity holds
    assert 40.0 < protocol.rest_volume_ml < 41.5
    assert abs(plant.cavity_pressure_kpa) < 1.0 and not plant.stalled


def test_a_snap_that_never_comes_ends_the_run_safely_at_the_structural_limit(library_data):
    act = actuator("[4//1]", library_data)          # Delta 4's structural maximum is 50 kPa
    parameters = PlantParameters(thresholds_kpa=((70.0, -28.5),), mode="quasi-static",
                                 syringe_capacity_ml=100.0, syringe_fill_ml=60.0)
    plant = Plant(act, parameters)
    plan = plan_for(act, rate_ml_min=20.0, cycles=1, margin_kpa=3.0, fill="prefilled", **LIMITS)
    assert (plan.ceiling.kpa, plan.ceiling.what) == (49.0, "the modules' structural limit")
    protocol = Protocol(plan)
    flows = drive(protocol, plant)
    assert protocol.phase == "aborted"
    assert protocol.fault["kind"] == "missing_snap"
    assert "Delta 4 mm" in protocol.fault["message"] and "structural limit (49 kPa)" in protocol.fault["message"]
    assert flows == [20.0, -20.0, 0.0]        # up, then straight back towards 0 kPa, then stop
    assert plant.structural_fault is None and abs(plant.cavity_pressure_kpa) < 1.0


def test_a_pump_fault_stops_the_protocol_without_pumping_again(library_data):
    act = actuator("[3//1]", library_data)
    plant = Plant(act, PlantParameters(mode="quasi-static", syringe_capacity_ml=20.0,
                                       syringe_fill_ml=5.0))      # runs dry on the way up
    protocol = Protocol(plan_for(act, rate_ml_min=20.0, cycles=1, margin_kpa=3.0, fill="prefilled", **LIMITS))
    flows = drive(protocol, plant)
    assert protocol.phase == "aborted" and protocol.fault["kind"] == "pump_fault"
    assert flows == [20.0, 0.0]


def test_the_tightest_of_pump_sensor_and_structural_limits_is_the_ceiling(library_data):
    act = actuator("[3//1]", library_data)
    plan = plan_for(act, rate_ml_min=10.0, cycles=1, margin_kpa=3.0, fill="pump",
                    pump_pressure_kpa=(-45.0, 40.0), pump_volume_ml=(-10.0, 80.0),
                    sensor_range_kpa=(-30.0, 103.4), limit_guard_kpa=1.0)
    assert (plan.ceiling.kpa, plan.ceiling.what) == (39.0, "the pump's pressure limit")
    assert (plan.floor.kpa, plan.floor.what) == (-29.0, "the sensor's range")


def test_thresholds_over_specimens_separate_the_spread_between_and_within():
    rng = np.random.default_rng(0)
    means = [26.0, 27.0, 25.5, 26.5]
    per_specimen = []
    for k, mean in enumerate(means):
        values = mean + 0.1 * rng.standard_normal(5)
        per_specimen.append((f"S{k}", ThresholdEstimate(float(values.mean()), float(values.std(ddof=1)), 5)))
    fit = combine_thresholds(per_specimen)
    assert fit.n == 20 and fit.specimens == 4
    assert fit.mean_kpa == pytest.approx(np.mean([e.mean_kpa for _, e in per_specimen]))
    assert fit.within_kpa == pytest.approx(0.1, rel=0.5)
    assert fit.between_kpa == pytest.approx(np.std(means, ddof=1), rel=0.1)
    assert fit.standard_error_kpa == pytest.approx(np.std([e.mean_kpa for _, e in per_specimen], ddof=1) / 2)
    assert fit.spread_kpa == pytest.approx(math.hypot(fit.between_kpa, fit.within_kpa))


def test_a_measured_library_loads_with_its_provenance_and_extras(library_data):
    data = copy.deepcopy(library_data)
    data["provenance"] = {"source": "measured", "operator": "ana", "specimens": [{"id": "S1"}]}
    t = data["module_types"]["3"]
    t["thresholds_kpa"]["plus"].update(source="measured", standard_error=0.05, specimens=3, n=9,
                                       spread_between_specimens=0.8, spread_within_specimen=0.2)
    t["cavity"]["compliance_ml_per_kpa"].update(source="measured", spread=0.02, standard_error=0.01, n=3)
    library = parse_library(data)
    assert library.provenance["operator"] == "ana"
    assert library.module_type(3).p_plus.spread_within_kpa == 0.2
    assert library.module_type(3).cavity_spreads == {"compliance_ml_per_kpa": 0.02}
    assert parse_library(library_data).provenance is None          # older libraries: unchanged


@pytest.mark.parametrize("change, message", [
    (lambda t: t["thresholds_kpa"]["plus"].update(spread_within_specimen=5.0), "exceeds the whole spread"),
    (lambda t: t["cavity"]["rest_volume_ml"].update(standard_error=-1.0), "must be >= 0"),
    (lambda t: t["cavity"]["rest_volume_ml"].update(n=0), "whole number"),
    (lambda t: t["keys"]["B"]["u_z_mm"].update(spred=0.1), "spred"),
])
def test_bad_measured_entries_are_refused_naming_the_key(library_data, change, message):
    change(library_data["module_types"]["3"])
    with pytest.raises(LibraryError, match=message):
        parse_library(library_data)


def test_the_plant_draws_each_unit_its_own_cavity_from_the_spreads(library_data):
    batch = draw_batch_library(5)
    act = actuator("[3//1;3//4]", batch)
    first, again = specimen_truth(act, 7), specimen_truth(act, 7)
    assert first == again                                      # the seed is the specimen
    c = [u.compliance_ml_per_kpa for u in first.cavities]
    assert c[0] != c[1]
    assert specimen_truth(act, 8).cavities != first.cavities
    shipped = actuator("[3//1;3//4]", library_data)
    plant = Plant(shipped, seed=7)
    assert all(u is t.cavity for u, t in zip(plant.unit_cavities, shipped.module_types))
    assert plant.thresholds_kpa == Plant(shipped, seed=7).thresholds_kpa


def test_a_dry_cavity_fills_at_zero_then_follows_its_curve(library_data):
    act = actuator("[3//1]", library_data)
    plant = Plant(act, PlantParameters(dry_start=True, mode="quasi-static", syringe_capacity_ml=100.0,
                                       syringe_fill_ml=100.0))
    plant.set_flow(20.0)
    plant.advance(60.0)                                        # 20 mL in: half full, vented
    assert not plant.primed and plant.cavity_pressure_kpa == 0.0
    assert plant.sensor_pressure_kpa == pytest.approx(plant.parameters.tube_resistance_kpa_s_per_ml / 3)
    plant.advance(150.0)                                       # 50 mL in: full, 10 mL into the curve
    assert plant.primed
    expected = act.module_types[0].cavity.volume_ml(plant.cavity_pressure_kpa, False)
    assert expected == pytest.approx(50.0 - plant.parameters.node_compliance_ml_per_kpa
                                     * plant.pump_pressure_kpa, abs=1e-6)
    assert abs(plant.volume_balance_error_ml) < 1e-9


def test_a_unit_scatters_about_its_own_threshold_from_snap_to_snap(library_data):
    library_data["module_types"]["3"]["thresholds_kpa"]["plus"]["spread_within_specimen"] = 0.5
    act = actuator("[3//1]", library_data)
    plant = Plant(act, PlantParameters(mode="quasi-static", syringe_capacity_ml=200.0,
                                       syringe_fill_ml=100.0), seed=2)
    own = plant.unit_threshold_means_kpa[0][0]
    snaps = []
    for _ in range(6):
        plant.set_flow(30.0)
        plant.advance(plant.t_s + 600.0, until_sensor_kpa=own + 7.0)
        plant.set_flow(-30.0)
        plant.advance(plant.t_s + 600.0, until_sensor_kpa=-35.0)
    snaps = [s.pressure_kpa for s in plant.snaps if s.direction == "+"]
    assert len(snaps) == 6 and len(set(snaps)) == 6
    assert abs(np.mean(snaps) - own) < 0.5 and 0.1 < np.std(snaps) < 1.0


def test_the_operator_speaks_on_the_streams_of_the_moment_it_is_made(monkeypatch):
    """Not on the stderr of the moment the module was first imported (a caller's capture of
    it, closed since: 'I/O operation on closed file' on the next session)."""
    import io
    from muaori_ros.characterise.session import Operator
    now = io.StringIO()
    monkeypatch.setattr("sys.stderr", now)
    Operator("sim").say("specimen S1")
    assert now.getvalue() == "muaori characterise: specimen S1\n"


def test_a_tracked_unit_reaches_its_keys_at_its_own_thresholds(library_data):
    """The tracker twin's truth: a unit that snaps 1.2 kPa early is at key B just before its
    own p+ and at C just after it, not at the type's mean (sim_driver.tracker)."""
    from sim_driver.tracker import unit_poses
    act = actuator("[3//1]", library_data)
    module_type = act.module_types[0]
    own = (module_type.p_plus.mean_kpa - 1.2, module_type.p_minus.mean_kpa + 0.8)
    branches = np.array([[0], [1], [1], [0]])
    pressures = np.array([own[0], own[0], own[1], own[1]])
    _, tips = unit_poses(act, branches, pressures, [own])
    for i, key in enumerate(["B", "C", "E", "F"]):
        at_mean = act.pose(int(branches[i, 0]), act.module_types[0].key_pressures_kpa[key]).tip_mm
        assert tips[i] == pytest.approx(at_mean, abs=1e-9), key
    _, at_type = unit_poses(act, branches, pressures)
    assert np.linalg.norm(at_type[0] - tips[0]) > 0.01   # the type's keys put B 1.2 kPa later


def test_the_key_fit_puts_each_specimens_keys_at_its_own_measured_thresholds(library_data):
    from types import SimpleNamespace
    from muaori_ros.characterise.key_poses import specimen_thresholds
    act = actuator("[3//1]", library_data)
    seen = {"plus": ThresholdEstimate(25.0, 0.1, 3), "minus": ThresholdEstimate(None, None, 0)}
    log = SimpleNamespace(thresholds={3: seen})
    assert specimen_thresholds(act, log, {"3": (26.5, -21.0)}) == {"3": (25.0, -21.0)}
    assert specimen_thresholds(act, SimpleNamespace(thresholds={}), {"3": (26.5, -21.0)}) == {"3": (26.5, -21.0)}


def test_the_tracker_clock_is_aligned_on_the_lag_most_snaps_share():
    """A 3 mm module's tip jumps 9 mm at its outward snaps and barely moves at its inward
    ones: half the snaps lag their nearest jump by half a cycle. The lag is the one the
    jumping snaps share (the median over every snap's nearest jump put it 90 s off)."""
    from muaori_ros.characterise.key_poses import TipTrack, clock_offset
    t = np.arange(0.0, 1300.0, 0.1)
    rng = np.random.default_rng(0)
    tip = rng.normal(0.0, 0.1, (len(t), 3))
    outward = np.array([496.5, 871.7, 1246.3])          # the tracker's clock: 0.37 s behind the log's
    for jump in outward:
        tip[t >= jump] += (0.0, 0.0, 9.0)
    snaps = list(outward + 0.37) + [316.0, 690.0, 1064.0]       # the inward ones: no jump
    offset, matched = clock_offset(TipTrack("t.csv", t, tip, None), sorted(snaps))
    assert offset == pytest.approx(0.37, abs=0.1) and matched == 3
