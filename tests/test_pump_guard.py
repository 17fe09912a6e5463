"""The pump guard's rules, whatever sequence of readings and commands it sees."""
import math

import pytest
from hypothesis import given, strategies as st

from muaori_ros.drivers.pump_guard import PumpGuard, SafetyLimits
from muaori_ros.errors import ParameterError

LIMITS = SafetyLimits(max_pressure_kpa=50.0, min_pressure_kpa=-40.0, max_volume_ml=20.0,
                      min_volume_ml=-15.0, max_rate_ml_min=30.0, stale_pressure_s=0.5)

events = st.lists(st.one_of(
    st.tuples(st.just("pressure"), st.sampled_from(["valid", "saturated_high", "saturated_low", "stale"]),
              st.floats(-80, 80)),
    st.tuples(st.just("volume"), st.floats(-30, 30)),
    st.tuples(st.just("command"), st.sampled_from(["flow", "stop", "reset"]), st.floats(-40, 40)),
    st.tuples(st.just("wait"), st.floats(0, 1))), max_size=40)


@given(events)
def test_whatever_happens_the_guard_never_lets_the_pump_run_towards_a_crossed_limit(sequence):
    guard, now, flow = PumpGuard(LIMITS), 0.0, 0.0
    for event in sequence:
        if event[0] == "pressure":
            guard.on_pressure(now, event[1], event[2])
        elif event[0] == "volume":
            guard.on_volume(event[1])
        elif event[0] == "wait":
            now += event[1]
        else:
            decision = guard.command(now, event[1], event[2])
            flow = 0.0 if decision.trip else decision.flow_ml_min
            if decision.trip:
                guard.trip(decision.trip)
        if guard.violation(now, flow):
            guard.trip(guard.violation(now, flow))
            flow = 0.0
        if flow:
            assert not guard.latched and abs(flow) <= LIMITS.max_rate_ml_min
            assert guard.pressure_t_s is not None and now - guard.pressure_t_s <= LIMITS.stale_pressure_s
            if flow > 0:
                assert guard.pressure_kpa < 50.0 and guard.volume_ml < 20.0 and guard.saturated != "high"
            else:
                assert guard.pressure_kpa > -40.0 and guard.volume_ml > -15.0 and guard.saturated != "low"


def test_a_fresh_guard_refuses_flow_without_latching():
    decision = PumpGuard(LIMITS).command(0.0, "flow", 5.0)
    assert decision.flow_ml_min == 0.0 and decision.refused and not decision.trip


def test_reset_clears_the_latch():
    guard = PumpGuard(LIMITS)
    guard.on_pressure(0.0, "valid", 10.0)
    guard.trip("test")
    assert guard.command(0.1, "flow", 5.0).refused
    guard.command(0.1, "reset", 0.0)
    assert guard.command(0.1, "flow", 5.0).flow_ml_min == 5.0


@pytest.mark.parametrize("kwargs", [dict(max_pressure_kpa=-1.0), dict(min_volume_ml=1.0),
                                    dict(stale_pressure_s=0.0), dict(max_rate_ml_min=math.nan)])
def test_nonsense_limits_are_refused(kwargs):
    with pytest.raises(ParameterError):
        SafetyLimits(**kwargs)
