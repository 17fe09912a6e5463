"""The plant's kept answers change no bit: the same runs with every one of them off.

The plant and its quasi-static engine keep what cannot change between samples (the quiet
band inside which an instant needs no checks, the segment's levels, the levels the flow
moves towards, the last solve, the cavity's last two points). A reference plant here forgets
all of them before every use; both must give the same floats, snaps and faults."""
import math

import pytest

from sim_driver.engines import QuasiStaticEngine
from sim_driver.parameters import Faults
from sim_driver.plant import Plant
from tests.sim_scenes import plant as make_plant


class ForgetfulEngine(QuasiStaticEngine):
    def segment(self, *args):
        self._reachable = (None, math.nan, math.nan, ())
        self._last_solve = (math.nan,) * 5
        return super().segment(*args)

    def _solve_scalar(self, *args):
        self._last_solve = (math.nan,) * 5
        return super()._solve_scalar(*args)


class ForgetfulPlant(Plant):
    """Every instant checked, every level and solve and cavity point computed afresh."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        engine = ForgetfulEngine(self.cavity, self.engine.r, self.engine.c1)
        self.engine = engine
        point = self.cavity.scalar_point
        nothing = (math.nan, math.nan)

        def fresh_point(p):
            self.cavity._kept_points = (math.nan, nothing, math.nan, nothing)
            return point(p)
        self.cavity.scalar_point = fresh_point

    def _snappable_units(self):
        snappable = super()._snappable_units()
        snappable.quiet_low, snappable.quiet_high = math.inf, -math.inf   # nothing is quiet
        return snappable

    def _levels(self, until):
        self._levels_memo = None
        return super()._levels(until)


def trace(p):
    """A cycle through every threshold with stops, a level-triggered reversal and a stall."""
    rows = []

    def step(dt):
        snaps = p.advance(p.t_s + dt)
        rows.append((repr(p.t_s), repr(p.pump_pressure_kpa), repr(p.cavity_pressure_kpa),
                     repr(p.pumped_volume_ml), repr(p.leaked_volume_ml), p.unit_states,
                     p.stalled, [tuple(map(repr, vars(s).values())) for s in snaps]))
    for flow, seconds in ((25.0, 120.0), (0.0, 5.0), (-25.0, 160.0), (0.0, 3.0), (25.0, 60.0)):
        p.set_flow(flow)
        for _ in range(int(seconds / 0.05)):
            step(0.05)
    p.set_flow(-20.0)
    p.advance(p.t_s + 60.0, until_sensor_kpa=-10.0)
    rows.append((repr(p.t_s), repr(p.sensor_pressure_kpa), p.stopped_at_level))
    for _ in range(200):
        step(0.05)
    rows.append([tuple(map(repr, vars(f).values())) for f in p.faults])
    return rows


@pytest.mark.parametrize("design, options", [
    ("[2//3;4//6;3//1]", {}),
    ("[2//3;4//6;3//1]", {"faults": Faults(leak_ml_min=4.0)}),
    ("[2//3;4//6;3//1]", {"faults": Faults(break_unit=1, break_pressure_kpa=20.0, break_leak_ml_min=1.0)}),
    ("[2//3;4//6;3//1]", {"faults": Faults(stall_at_pumped_ml=30.0)}),
    ("[2//3;4//6;3//1]", {"syringe_capacity_ml": 60.0, "syringe_fill_ml": 30.0}),   # the syringe's ends
    ("[2//3;4//6;3//1]", {"stall_pressure_kpa": 40.0, "sensor_position": "cavity"}),
    ("[2//3;4//6]", {"stall_pressure_kpa": 15.0}),    # both pump limits, no snap in between
], ids=["healthy", "leak", "break", "occlusion", "syringe", "over-pressure", "pump-limits"])
def test_the_kept_answers_give_the_same_run_to_the_bit(design, options):
    kept = make_plant(design, mode="quasi-static", output_period_s=0.05, **options)
    reference = ForgetfulPlant(kept.actuator, kept.parameters, seed=kept.seed)
    assert trace(kept) == trace(reference)
    assert len(kept.snaps) == len(reference.snaps) and (kept.snaps or kept.faults)


def test_a_structural_limit_is_reached_as_without_the_quiet_band():
    # a leak into deep vacuum at zero flow: the cavity falls to the library's minimum
    kept = make_plant("[2//3;4//6]", mode="quasi-static", faults=Faults(leak_ml_min=30.0))
    reference = ForgetfulPlant(kept.actuator, kept.parameters, seed=kept.seed)
    for p in (kept, reference):
        p.advance(400.0)
    assert kept.structural_fault is not None
    assert (kept.t_s, kept.cavity_pressure_kpa, kept.faults) == \
        (reference.t_s, reference.cavity_pressure_kpa, reference.faults)
