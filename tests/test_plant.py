import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muaori_ros.errors import SimulationError
from sim_driver.cycle import default_cycle_kpa, run_cycle
from sim_driver.parameters import Faults, PlantParameters
from sim_driver.plant import Plant, StepBudgetExceeded
from tests.sim_scenes import FIFTEEN, RIGID_WATER, TWELVE, actuator, plant

ENGINES = [({"mode": "quasi-static"}, False), ({"mode": "dynamic", "method": "exact"}, True),
           ({"mode": "dynamic", "method": "LSODA"}, False)]
ENGINE_IDS = ["quasi-static", "exact", "LSODA"]


def full_cycle(p, design_actuator=None):
    high, low = default_cycle_kpa(design_actuator or p.actuator)
    return run_cycle(p, high, low, 10.0)


def branches_around(p, snaps):
    """Unit branches just before and just after each snap, replayed from the start state."""
    state = np.zeros(p.n_units, dtype=int)
    for snap in snaps:
        before = state.copy()
        state[snap.unit] ^= 1
        yield snap, before, state.copy()


@pytest.mark.parametrize("options, linear", ENGINES, ids=ENGINE_IDS)
def test_volume_is_conserved_through_every_snap(options, linear):
    p = plant("[2//3;4//6;3//1]", linear=linear, **options)
    result = full_cycle(p)
    assert len(result.snaps) == 6
    c1 = p.parameters.node_compliance_ml_per_kpa
    for snap, before, after in branches_around(p, result.snaps):
        v_before = p.cavity.volume_ml(snap.pressure_kpa, before)
        v_after = p.cavity.volume_ml(snap.pressure_after_kpa, after)
        if p.mode == "quasi-static":  # node and cavity equilibrate together: count the node
            flow = (10.0 if snap.direction == "+" else -10.0) / 60.0
            v_before += c1 * snap.sensor_pressure_kpa
            v_after += c1 * float(p.engine.pump_pressure(snap.pressure_after_kpa, flow, 0.0))
        assert v_after == pytest.approx(v_before, abs=1e-9)
    # and over the whole run the pumped volume accounts for all the water
    assert abs(p.volume_balance_error_ml) < (1e-5 if p.engine.name == "LSODA" else 1e-9)


@pytest.mark.parametrize("options, linear", ENGINES, ids=ENGINE_IDS)
def test_pressure_drops_at_inflation_snaps_and_rises_at_deflation_snaps(options, linear):
    p = plant("[2//3;4//6]", linear=linear, **options)
    result = full_cycle(p)
    directions = [s.direction for s in result.snaps]
    assert directions == ["+", "+", "-", "-"]
    for snap in result.snaps:
        jump = snap.pressure_after_kpa - snap.pressure_kpa
        assert (jump < -0.5) if snap.direction == "+" else (jump > 0.5)


def test_full_cycle_snaps_every_bistable_unit_out_once_and_in_once():
    p = plant(TWELVE, mode="quasi-static")
    result = full_cycle(p)
    bistable = [k for k in range(12) if p.bistable[k]]
    assert len(bistable) == 9
    for k in range(12):
        mine = [s.direction for s in result.snaps if s.unit == k]
        assert mine == (["+", "-"] if k in bistable else [])
    assert p.unit_states == (0,) * 12
    assert [ph.outcome for ph in result.phases] == ["reached"] * 3


def test_a_group_snaps_as_several_events_at_its_units_own_thresholds():
    p = plant("[3//1;3//2;3//3]", mode="quasi-static")
    result = full_cycle(p)
    outs = [s for s in result.snaps if s.direction == "+"]
    assert len(outs) == 3 and len({s.t_s for s in outs}) == 3
    for s in outs:
        assert s.pressure_kpa == pytest.approx(p.p_plus[s.unit], abs=1e-9)
    assert sorted(s.pressure_kpa for s in outs) == [s.pressure_kpa for s in outs]


def test_equal_thresholds_snap_one_by_one_lowest_index_first():
    equal = ((26.0, -21.0),) * 3
    p = plant("[3//1;3//2;3//3]", mode="quasi-static", thresholds_kpa=equal)
    p.set_flow(10.0)
    snaps = p.advance(400.0, until_sensor_kpa=40.0)
    assert [s.unit for s in snaps] == [0, 1, 2]
    assert all(s.pressure_kpa == pytest.approx(26.0, abs=1e-9) for s in snaps)
    assert snaps[0].t_s < snaps[1].t_s < snaps[2].t_s  # the drop after each defers the next


@pytest.mark.parametrize("options, linear", ENGINES, ids=ENGINE_IDS)
def test_zero_flow_holds_pressure(options, linear):
    p = plant("[2//3;4//6]", linear=linear, **options)
    p.set_flow(10.0)
    p.advance(200.0, until_sensor_kpa=25.0)
    p.set_flow(0.0)
    p.advance(p.t_s + 2.0)                # the tube relaxes (dynamic) within 2 s
    held = (p.sensor_pressure_kpa, p.cavity_pressure_kpa, p.unit_states, p.pumped_volume_ml)
    assert p.advance(p.t_s + 500.0) == []
    assert p.sensor_pressure_kpa == pytest.approx(held[0], abs=1e-7)
    assert p.cavity_pressure_kpa == pytest.approx(held[1], abs=1e-7)
    assert (p.unit_states, p.pumped_volume_ml) == held[2:]
    assert p.sensor_pressure_kpa == pytest.approx(p.cavity_pressure_kpa, abs=1e-6)


@pytest.mark.parametrize("options, linear", ENGINES, ids=ENGINE_IDS)
def test_no_snap_without_a_crossing(options, linear):
    p = plant("[2//3;4//6]", linear=linear, **options)
    lowest = float(np.min(p.p_plus[p.bistable]))
    p.set_flow(5.0)
    # Stop half a kPa short of the lowest threshold (cavity side: the sensor reads R q more).
    assert p.advance(500.0, until_sensor_kpa=lowest - 0.5) == []
    p.set_flow(0.0)
    assert p.advance(p.t_s + 100.0) == []
    p.set_flow(-5.0)
    assert p.advance(p.t_s + 500.0, until_sensor_kpa=-5.0) == []
    assert p.unit_states == (0, 0)


def test_a_threshold_reached_exactly_snaps_once():
    p = plant("[3//1]", mode="quasi-static", thresholds_kpa=((26.0, -21.0),),
              sensor_position="cavity")
    p.set_flow(10.0)
    snaps = p.advance(300.0, until_sensor_kpa=26.0)   # stop exactly on the threshold
    assert [s.unit for s in snaps] == [0]
    p.set_flow(0.0)
    assert p.advance(p.t_s + 50.0) == []


def test_thresholds_are_drawn_per_unit_from_the_library_with_the_seed():
    a = plant(TWELVE, seed=7, mode="quasi-static")
    b = plant(TWELVE, seed=7, mode="quasi-static")
    c = plant(TWELVE, seed=8, mode="quasi-static")
    assert a.thresholds_kpa == b.thresholds_kpa != c.thresholds_kpa
    draws = np.array([plant("[3//1;3//2;3//3;3//4]", seed=s, mode="quasi-static").p_plus
                      for s in range(200)]).ravel()
    assert draws.mean() == pytest.approx(26.1, abs=0.15)       # paper: 26.1 +- 0.9 kPa
    assert draws.std() == pytest.approx(0.9, rel=0.15)


def test_same_seed_gives_the_same_run():
    runs = [full_cycle(plant(TWELVE, seed=3, mode="quasi-static")).snaps for _ in range(2)]
    assert runs[0] == runs[1]


@pytest.mark.parametrize("flow_ml_min, design, options", [
    (10.0, "[2//3;4//6]", dict(RIGID_WATER, method="exact")),
    (10.0, "[2//3;4//6]", dict(RIGID_WATER, method="LSODA")),
    (100.0, FIFTEEN, dict(RIGID_WATER, method="LSODA")),
    (100.0, FIFTEEN, {"method": "Radau"}),
    (0.001, "[3//1]", dict(RIGID_WATER, method="LSODA")),
    (0.001, "[3//1]", dict(RIGID_WATER, method="exact")),
], ids=["rigid-exact", "rigid-lsoda", "fast-n15-lsoda", "fast-n15-soft-radau", "slow-lsoda",
        "slow-exact"])
def test_stiff_and_extreme_scenes_finish_with_finite_results_and_bounded_steps(
        flow_ml_min, design, options):
    p = plant(design, linear=options["method"] == "exact", mode="dynamic", **options)
    p.set_flow(flow_ml_min)
    level = 30.0 if flow_ml_min < 1 else 45.0
    p.advance(1e7, until_sensor_kpa=level)
    assert p.stopped_at_level and math.isfinite(p.cavity_pressure_kpa)
    snaps = p.advance(p.t_s + 0.1)
    assert all(math.isfinite(s.pressure_after_kpa) for s in snaps)
    assert p.stats["steps"] < 20_000 and p.stats["rhs_evaluations"] < 50_000
    assert abs(p.volume_balance_error_ml) < 1e-4


def test_explicit_rk45_on_rigid_water_stops_with_a_clear_error_instead_of_crawling():
    p = plant("[2//3;4//6]", mode="dynamic", method="RK45", max_rhs_evaluations=20_000,
              **RIGID_WATER)
    p.set_flow(10.0)
    with pytest.raises(StepBudgetExceeded, match="RK45: more than 20000"):
        p.advance(60.0)


def test_quasi_static_and_dynamic_agree_where_both_apply():
    """Stated tolerance: snap times within 1e-6 s, sensor pressure within 0.01 kPa at
    samples more than 10 tube time constants from any jump (soft tube, R C = 26 ms)."""
    traces = {}
    for mode in ("quasi-static", "dynamic"):
        p = plant("[2//3;4//6;3//1]", linear=True, mode=mode)
        traces[mode] = run_cycle(p, 45.0, -36.0, 10.0, record_period_s=0.01), p
    (quasi, _), (dynamic, pd) = traces["quasi-static"], traces["dynamic"]
    assert [(s.unit, s.direction) for s in quasi.snaps] == [(s.unit, s.direction)
                                                            for s in dynamic.snaps]
    for a, b in zip(quasi.snaps, dynamic.snaps):
        assert a.t_s == pytest.approx(b.t_s, abs=1e-6)
    n = min(len(quasi.trace["t_s"]), len(dynamic.trace["t_s"]))
    jumps = np.array([0.0] + [s.t_s for s in dynamic.snaps] + [ph.t_end_s for ph in dynamic.phases])
    times = dynamic.trace["t_s"][:n]
    far = np.min(np.abs(times[:, None] - jumps[None, :]), axis=1) > 10 * pd.parameters.tube_time_constant_s
    difference = np.abs(quasi.trace["sensor_pressure_kpa"][:n] - dynamic.trace["sensor_pressure_kpa"][:n])
    assert far.sum() > 0.9 * n and difference[far].max() < 0.01
    # and close to a jump they differ: the dynamic mode resolves the tube's relaxation
    assert difference.max() > 0.5


def test_mode_is_chosen_from_the_tube_time_constant_and_reported():
    soft = plant("[3//1]")
    rigid = plant("[3//1]", **RIGID_WATER)
    assert soft.mode == "dynamic" and "0.0257 s > 0.1 x output period" in soft.mode_reason
    assert rigid.mode == "quasi-static" and rigid.describe()["engine"] == "quasi-static"
    assert plant("[3//1]", mode="dynamic", **RIGID_WATER).describe()["reason"] == "forced"
    assert plant("[3//1]", linear=True).engine.name == "exact"
    assert plant("[K//;K//]").describe()["events"] == "none (no bistable module)"


def test_ten_minutes_of_a_twelve_module_cycle_in_quasi_static_mode_have_all_snaps():
    p = plant(TWELVE, mode="quasi-static")
    high, low = default_cycle_kpa(p.actuator)
    result = run_cycle(p, high, low, 10.0, record_period_s=0.01)
    assert p.t_s > 600.0 and len(result.snaps) == 18
    assert len(result.trace["t_s"]) == pytest.approx(p.t_s / 0.01, abs=2)


def test_syringe_running_dry_stalls_the_pump_and_says_so():
    p = plant("[2//3;4//6]", mode="quasi-static", syringe_capacity_ml=10.0, syringe_fill_ml=5.0)
    p.set_flow(10.0)
    p.advance(100.0, until_sensor_kpa=40.0)
    assert p.stalled and not p.stopped_at_level
    assert p.syringe_remaining_ml == pytest.approx(0.0, abs=1e-12)
    assert p.faults[-1].kind == "stall" and "syringe empty" in p.faults[-1].detail
    assert p.faults[-1].t_s == pytest.approx(30.0)        # 5 mL at 10 mL/min
    assert p.t_s == 100.0                                 # time goes on, the pump does not
    p.set_flow(10.0)                     # still empty: stalls again at once
    assert p.stalled and p.flow_ml_min == 0.0
    p.set_flow(-10.0)                    # withdrawing is possible
    assert not p.stalled


def test_occlusion_fault_stalls_at_its_volume():
    p = plant("[3//1]", mode="quasi-static", faults=Faults(stall_at_pumped_ml=2.0))
    p.set_flow(6.0)
    p.advance(100.0)
    assert p.stalled and p.pumped_volume_ml == pytest.approx(2.0)
    assert "occlusion" in p.faults[-1].detail


def test_over_pressure_stalls_the_pump():
    p = plant("[K//]", mode="quasi-static", stall_pressure_kpa=30.0)
    p.set_flow(10.0)
    p.advance(1000.0)
    assert p.stalled and p.faults[-1].detail == "over-pressure 30.00 kPa"
    # stopped: the resistive drop is gone, the sensor reads the cavity
    assert p.sensor_pressure_kpa == pytest.approx(p.cavity_pressure_kpa)
    assert p.cavity_pressure_kpa == pytest.approx(30.0 - 10.0 / 60 * 6.415, abs=0.05)


def test_leak_lowers_pressure_at_zero_flow():
    p = plant("[3//1]", mode="quasi-static", faults=Faults(leak_ml_min=0.5))
    p.set_flow(10.0)
    p.advance(100.0, until_sensor_kpa=15.0)
    p.set_flow(0.0)
    start = p.cavity_pressure_kpa
    p.advance(p.t_s + 60.0)
    assert p.leaked_volume_ml > 0.5 and p.cavity_pressure_kpa < start - 0.5
    assert abs(p.volume_balance_error_ml) < 1e-9


def test_a_broken_unit_stops_snapping():
    p = plant("[3//1;3//2]", mode="quasi-static", thresholds_kpa=((26.0, -21.0), (27.0, -21.5)),
              faults=Faults(break_unit=1, break_pressure_kpa=20.0))
    result = run_cycle(p, 40.0, -35.0, 10.0)
    assert [(s.unit, s.direction) for s in result.snaps] == [(0, "+"), (0, "-")]
    assert p.broken_units == (1,) and any(f.kind == "break" for f in p.faults)


@pytest.mark.parametrize("options, message", [
    ({"tube_resistance_kpa_s_per_ml": -1.0}, "tube_resistance_kpa_s_per_ml must be"),
    ({"syringe_capacity_ml": 0.0}, "syringe_capacity_ml must be"),
    ({"node_compliance_ml_per_kpa": float("nan")}, "node_compliance_ml_per_kpa is NaN"),
    ({"syringe_capacity_ml": 10.0, "syringe_fill_ml": 20.0}, "syringe_fill_ml 20.0 must lie"),
    ({"mode": "fast"}, "mode 'fast'"),
    ({"thresholds_kpa": ((26.0, -21.0),)}, "thresholds_kpa has 1 entries"),
    ({"thresholds_kpa": ((float("nan"), -21.0), (30.0, -20.0))}, "two finite numbers"),
    ({"faults": Faults(leak_ml_min=float("nan"))}, "leak_ml_min must be a finite"),
    ({"faults": Faults(break_unit=5)}, "break_unit 5"),
])
def test_bad_scene_parameters_are_refused_with_a_message(options, message):
    with pytest.raises(SimulationError, match=message):
        Plant(actuator("[2//3;4//6]"), PlantParameters(**options))


def test_bad_commands_are_refused():
    p = plant("[3//1]", mode="quasi-static")
    for flow in (float("nan"), float("inf"), 1e6):
        with pytest.raises(SimulationError):
            p.set_flow(flow)
    p.advance(5.0)
    with pytest.raises(SimulationError, match="before now"):
        p.advance(1.0)
    with pytest.raises(SimulationError, match="finite"):
        p.advance(float("nan"))


def test_a_reset_past_the_opposite_threshold_is_refused_not_looped():
    # A tiny compliance and a huge pop volume: the drop would cross p- at once (Zeno).
    from dataclasses import replace
    a = actuator("[3//1]")
    cavity = replace(a.module_types[0].cavity, compliance_ml_per_kpa=0.01, pop_volume_ml=3.0)
    a.module_types = (replace(a.module_types[0], cavity=cavity),)
    p = Plant(a, PlantParameters(mode="quasi-static", syringe_capacity_ml=100.0), seed=0)
    p.set_flow(1.0)
    with pytest.raises(SimulationError, match="instantaneous-snap model does not hold"):
        p.advance(600.0)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([-40.0, -10.0, -1.0, 0.0, 1.0, 10.0, 40.0]),
                          st.floats(0.0, 120.0)), min_size=1, max_size=8),
       st.sampled_from(ENGINE_IDS[:2]), st.integers(0, 50))
def test_any_command_sequence_keeps_volume_and_alternates_snaps(commands, engine, seed):
    options, linear = ENGINES[ENGINE_IDS.index(engine)]
    p = plant("[2//3;4//6;3//1]", linear=linear, seed=seed, **options)
    snaps = []
    for flow, duration in commands:
        p.set_flow(flow)
        snaps += p.advance(p.t_s + duration)
        assert math.isfinite(p.sensor_pressure_kpa) and math.isfinite(p.cavity_pressure_kpa)
    assert abs(p.volume_balance_error_ml) < 1e-9
    for unit in range(3):
        mine = [s.direction for s in snaps if s.unit == unit]
        assert mine == ["+", "-"] * (len(mine) // 2) + ["+"] * (len(mine) % 2)
        assert p.unit_states[unit] == len(mine) % 2
    assert all((s.pressure_after_kpa < s.pressure_kpa) == (s.direction == "+") for s in snaps)
    assert [s.t_s for s in snaps] == sorted(s.t_s for s in snaps)


@pytest.mark.parametrize("seed", [-1, 1.5, True, "3"])
def test_a_seed_that_is_not_a_non_negative_integer_is_refused(seed):
    with pytest.raises(SimulationError, match="seed must be an integer >= 0"):
        plant("[3//1]", seed=seed)


@pytest.mark.parametrize("p_kpa", [-1e6, -2e4, -60.0, 0.0, 60.0, 2e4, 1e6])
def test_cavity_compliance_stays_positive_and_finite_far_beyond_the_limits(p_kpa):
    p = plant("[2//3;4//6]", mode="dynamic", method="LSODA")
    with np.errstate(over="raise", divide="raise", invalid="raise"):
        compliance = float(p.cavity.compliance(p_kpa))
    assert math.isfinite(compliance) and compliance > 0.0


@pytest.mark.parametrize("p_kpa", [-5000.0, -166.0, -80.0, -30.0, 0.5, 30.0, 80.0, 249.0, 5000.0])
def test_cavity_compliance_is_the_slope_of_its_volume(p_kpa):
    cavity = plant("[2//3;4//6]", mode="dynamic", method="LSODA").cavity
    h = 1e-4 * (1.0 + abs(p_kpa))
    slope = float(cavity.elastic_ml(p_kpa + h) - cavity.elastic_ml(p_kpa - h)) / (2 * h)
    assert float(cavity.compliance(p_kpa)) == pytest.approx(slope, rel=1e-5)


@pytest.mark.parametrize("options, linear", ENGINES, ids=ENGINE_IDS)
def test_a_leak_into_deep_vacuum_latches_a_structural_fault_at_the_limit(options, linear):
    p = plant("[2//3;4//6]", linear=linear, faults=Faults(leak_ml_min=50.0), **options)
    low, _ = p.structural_limits_kpa
    p.set_flow(10.0)
    p.advance(600.0)
    fault = p.structural_fault
    assert fault is not None and fault.kind == "structural" and "structural minimum" in fault.detail
    assert fault.t_s < 120.0                         # 20 mL of cavity drain at 40 mL/min net
    assert p.cavity_pressure_kpa == pytest.approx(low, abs=0.5)
    assert p.stalled and p.flow_ml_min == 0.0
    held = p.cavity_pressure_kpa
    p.set_flow(10.0)                                 # latched: a new command does not move it
    p.advance(p.t_s + 100.0)
    assert p.stalled and p.cavity_pressure_kpa == pytest.approx(held, abs=0.05)
    assert [f.kind for f in p.faults].count("structural") == 1
    assert abs(p.volume_balance_error_ml) < 1e-4


def test_a_cycle_ends_at_a_structural_fault_and_names_it():
    p = plant("[2//3;4//6]", mode="dynamic", method="LSODA", faults=Faults(leak_ml_min=12.0))
    result = run_cycle(p, 42.0, -35.0, 10.0)
    assert result.phases[-1].outcome.startswith("fault: cavity at")
    assert any(f.kind == "structural" for f in result.faults)
    assert p.cavity_pressure_kpa > p.structural_limits_kpa[0] - 0.5


def test_a_cycle_beyond_the_structural_limits_is_refused():
    p = plant("[2//3;4//6]", mode="quasi-static")          # the 4 mm module stops at 50 kPa
    with pytest.raises(SimulationError, match="structural limits -60..50 kPa"):
        run_cycle(p, 1000.0, -36.0, 10.0)
    with pytest.raises(SimulationError, match="structural limits"):
        run_cycle(p, 40.0, -70.0, 10.0)


def test_a_stall_at_the_start_ends_the_phase_at_once():
    p = plant("[2//3;4//6]", mode="quasi-static", faults=Faults(stall_at_pumped_ml=0.0))
    result = run_cycle(p, 42.0, -35.0, 10.0)
    assert result.phases[0].outcome == "stalled: occlusion at 0 mL pumped"
    assert result.phases[0].t_end_s == 0.0


def test_a_forced_quasi_static_mode_refuses_a_dynamic_method():
    with pytest.raises(SimulationError, match="method 'LSODA' is a dynamic engine"):
        plant("[3//1]", mode="quasi-static", method="LSODA")


def test_auto_mode_reports_a_method_it_does_not_use():
    p = plant("[3//1]", method="Radau", output_period_s=1.0)
    assert p.mode == "quasi-static" and "method Radau unused" in p.describe()["reason"]


def test_a_recording_period_too_short_for_the_run_is_refused():
    p = plant("[3//1]", mode="quasi-static")
    p.start_recording(1e-9)
    p.set_flow(10.0)
    with pytest.raises(SimulationError, match="more than 10,000,000 samples"):
        p.advance(100.0)


# The stiff edges: a node of 1e-9 mL/kPa (R C = 6 ns), and 1e-12 mL/kPa behind 1e-6 kPa s/mL
# (R C = 1e-18 s, far below the float spacing of t at 100 s). Every engine ends the cycle or
# says in one line why not; where the exact engine runs, the others agree with it.
STIFF_EDGES = [("1e-9", {"node_compliance_ml_per_kpa": 1e-9}, True),
               ("1e-12", {"node_compliance_ml_per_kpa": 1e-12,
                          "tube_resistance_kpa_s_per_ml": 1e-6}, False)]
ALL_ENGINES = [{"mode": "quasi-static"}] + [{"mode": "dynamic", "method": m}
                                            for m in ("exact", "LSODA", "Radau", "BDF", "RK45",
                                                      "DOP853")]


@pytest.mark.parametrize("engine", ALL_ENGINES, ids=lambda e: e.get("method", e["mode"]))
@pytest.mark.parametrize("name, node, linear", STIFF_EDGES, ids=[e[0] for e in STIFF_EDGES])
def test_every_engine_ends_a_stiff_cycle_with_a_result_or_one_line(name, node, linear, engine):
    from sim_driver.cycle import check_cycle_run
    options = dict(node, **engine)
    if engine.get("method") in ("RK45", "DOP853"):
        options["max_rhs_evaluations"] = 5000      # explicit: the step is pinned at ~R C
    try:
        p = plant("[3//1]", linear=linear, **options)
        result = run_cycle(p, 30.0, -25.0, 10.0)
    except SimulationError as exc:
        message = str(exc)
        assert "\n" not in message
        explicit = engine.get("method") in ("RK45", "DOP853")
        assert (explicit and "right-hand-side evaluations" in message) or \
            (engine.get("method") == "exact" and not linear and "piecewise_linear" in message)
        return
    assert [p.outcome for p in result.phases] == ["reached"] * 3 and len(result.snaps) == 2
    check = check_cycle_run(p, result, 30.0, -25.0, 10.0)
    assert check.warnings == []
    assert abs(check.volume_balance_error_ml) <= check.volume_tolerance_ml
    if p.engine.name in ("LSODA", "Radau", "BDF") and linear:
        assert check.reference == "exact" and check.snaps_match
        assert check.end_time_error_s <= check.time_tolerance_s


def test_a_run_that_loses_volume_is_told_so_against_the_exact_engine():
    from sim_driver.cycle import check_cycle_run
    p = plant(linear=True, mode="dynamic", method="LSODA", rtol=1e-4, atol_kpa=1e-3,
              **RIGID_WATER)
    high, low = default_cycle_kpa(p.actuator)
    check = check_cycle_run(p, run_cycle(p, high, low, 10.0), high, low, 10.0)
    assert check.reference == "exact" and check.snaps_match
    assert check.end_time_error_s > check.time_tolerance_s > 0
    assert [w.split(" off by ")[0] for w in check.warnings] == ["volume balance", "end times"]
    # smooth curves have no exact engine: the balance alone is checked
    smooth = plant(mode="dynamic", method="LSODA", **RIGID_WATER)
    check = check_cycle_run(smooth, run_cycle(smooth, high, low, 10.0), high, low, 10.0)
    assert check.reference is None and check.warnings == [] and math.isnan(check.end_time_error_s)
