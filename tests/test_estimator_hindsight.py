"""Events as the whole log has them: units_in_hindsight, and how replay prints it."""
from muaori_ros.commands.replay import _units
from muaori_ros.estimation.estimator import Estimator
from muaori_ros.estimation.detector import Snap
from muaori_ros.model.actuator import load_actuator


def snap(t_s, pressure_kpa, z):
    return Snap(index=int(t_s * 50), t_s=t_s, volume_ml=t_s / 6.0, direction="+",
                pressure_before_kpa=pressure_kpa, pressure_after_kpa=pressure_kpa - 0.8,
                sensor_pressure_kpa=pressure_kpa + 1.0, step_kpa=-0.8, z=z,
                confidence=0.5 if z < 6.5 else 0.99, slope_kpa_per_ml=0.6, flow_ml_min=10.0)


def test_an_event_its_group_cannot_hold_is_a_false_alarm_in_hindsight_with_no_units():
    # paper_2unit's Delta 2 unit goes out at 17.5 kPa; a second, weak event there finds it out
    # already, and Delta 4's threshold is 17 kPa off: most probably a false alarm.
    estimator = Estimator(load_actuator("paper_2unit"), initial_state=0)
    estimator._attribute(snap(10.0, 17.5, 12.0))
    estimator._attribute(snap(12.0, 17.7, 6.2))
    estimator.finish()
    assert [e.attribution.units for e in estimator.events] == [1, 1]
    assert [e.units_in_hindsight for e in estimator.events] == [1, 0]


def test_replay_prints_the_units_in_hindsight_beside_the_live_count_where_they_differ():
    assert _units({"units": 1, "units_in_hindsight": None}) == 1
    assert _units({"units": 1, "units_in_hindsight": 1}) == 1
    assert _units({"units": 1, "units_in_hindsight": 2}) == "2 (live 1)"
    assert _units({"units": 1, "units_in_hindsight": 0}) == "0 (live 1)"
