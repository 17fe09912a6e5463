"""The pump drivers against the pump twins, byte level (direct) and over real PTYs alike."""
import time

import pytest

from muaori_ros.drivers import harvard_protocol as hp
from muaori_ros.drivers.errors import (DeviceLost, PumpCommandError, PumpLimitError,
                                       PumpStalled)
from muaori_ros.drivers.harvard_pump import Model33Pump, Pump, PumpLimits, UltraPump, open_pump
from muaori_ros.drivers.serial_link import SerialLink
from sim_driver.parameters import Faults
from sim_driver.pump_twin import Model33Twin, UltraPumpTwin
from tests.twin_rig import SETTLE_S, TIMEOUT_S, TRANSPORTS, make_plant, port_for, pty_serial, within

pytestmark = pytest.mark.parametrize("transport", TRANSPORTS)
FAST = 40.0  # plant seconds per wall second: short sleeps still pump millilitres


class Rig:
    """A twin on a plant and a driver on it, closed at the end of the test."""

    def __init__(self, transport, twin_factory=UltraPumpTwin, protocol="ultra", plant=None,
                 **twin_options):
        self.plant = plant or make_plant(time_scale=FAST)
        self.twin = twin_factory(self.plant, **twin_options)
        self._ctx = port_for(self.twin, transport)
        self.port, self.server = self._ctx.__enter__()
        self.protocol = protocol

    def open(self, **options):
        return within(5, open_pump, self.port, self.protocol, timeout_s=TIMEOUT_S,
                      settle_s=SETTLE_S, **options)

    def close(self):
        self._ctx.__exit__(None, None, None)


def wait_for(condition, what: str, deadline_s: float = 10.0):
    """Poll `condition` until it holds; fail after a generous deadline (a hang guard, not a
    timing assertion: the plant runs FAST times the wall, so it normally holds in ms)."""
    end = time.monotonic() + deadline_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > end:
            pytest.fail(f"still waiting after {deadline_s} s for {what}")
        time.sleep(0.005)


@pytest.fixture
def rig(request):
    rigs = []

    def make(transport, *args, **kwargs):
        r = Rig(transport, *args, **kwargs)
        rigs.append(r)
        return r
    yield make
    for r in rigs:
        r.close()


@pytest.mark.parametrize("model", ["pump33dds", "elite", "phd_ultra"])
def test_each_ultra_model_is_identified(transport, rig, model):
    r = rig(transport, model=model)
    with r.open() as pump:
        assert isinstance(pump, UltraPump) and isinstance(pump, Pump)
        assert pump.identity.model == model


def test_auto_detection_finds_the_model33(transport, rig):
    r = rig(transport, Model33Twin, protocol="auto")
    with r.open() as pump:
        assert isinstance(pump, Model33Pump) and pump.identity.text == "33V2.0"
        assert isinstance(pump, Pump)  # both command sets behind the one interface


def test_configure_reads_the_pumps_rate_range_and_rates_round_trip(transport, rig):
    r = rig(transport)
    with r.open() as pump:
        pump.configure_syringe(14.57, 10.0, force_percent=60)
        low, high = pump.infuse_range_ml_min
        assert 0 < low < 1e-3 and 20 < high < 30
        assert pump.set_infuse_rate(10.0) == pytest.approx(10.0)
        assert pump.set_withdraw_rate(0.05) == pytest.approx(0.05)  # sent as ul/min
        drive = r.twin.drives["a"]
        assert drive.diameter_mm == pytest.approx(14.57) and drive.force_percent == 60
        assert drive.withdraw_ml_min == pytest.approx(0.05)


def test_a_force_outside_the_models_range_is_refused_before_sending(transport, rig):
    r = rig(transport)
    with r.open() as pump:
        sent = len(r.twin.commands_seen)
        for force in (0, 0.5, 101, float("nan"), True):
            with pytest.raises(PumpLimitError, match="force .* outside the .* range 1 to 100 %"):
                pump.configure_syringe(14.57, 10.0, force_percent=force)
        assert r.twin.commands_seen[sent:] == []    # not even the diameter of a refused set-up


def test_rates_outside_pump_range_or_safety_limit_are_refused_before_sending(transport, rig):
    r = rig(transport)
    with r.open(limits=PumpLimits(max_rate_ml_min=15.0)) as pump:
        pump.configure_syringe(14.57, 10.0)
        sent = len(r.twin.commands_seen)
        with pytest.raises(PumpLimitError, match="safety limit"):
            pump.set_infuse_rate(20.0)
        pump.configure_syringe(3.0, 1.0)  # small syringe: pump's own maximum ~1.1 mL/min
        sent = len(r.twin.commands_seen)
        with pytest.raises(PumpLimitError, match="pump's range"):
            pump.set_infuse_rate(5.0)
        for bad in (0.0, -1.0, float("nan")):
            with pytest.raises(PumpLimitError):
                pump.set_infuse_rate(bad)
        assert len(r.twin.commands_seen) == sent


def test_pump_error_replies_become_pump_command_errors(transport, rig):
    r = rig(transport)
    with r.open() as pump:
        with pytest.raises(PumpCommandError) as error:
            pump.command("frobnicate")
        assert error.value.kind == "command" and error.value.reason == "Unknown command"
        with pytest.raises(PumpCommandError) as error:
            pump.command("irate 10 furlongs")
        assert error.value.kind == "argument" and error.value.argument == "furlongs"
        with pytest.raises(PumpCommandError) as error:
            pump.command("diameter 900")
        assert error.value.kind == "range" and error.value.argument == "900"


def test_infusing_moves_the_plant_and_the_counters_agree(transport, rig):
    r = rig(transport)
    with r.open() as pump:
        pump.configure_syringe(14.57, 10.0)
        pump.clear_volumes()
        pump.set_infuse_rate(10.0)
        pump.infuse()
        assert pump.state().motion == "infusing" and pump.last_prompt is hp.Prompt.INFUSING
        wait_for(lambda: pump.volumes().infused_ml > 0.8, "0.8 mL infused")
        pump.stop()
        volumes = pump.volumes()
        assert volumes.infused_ml > 0.2 and volumes.withdrawn_ml == 0.0
        assert volumes.infused_ml == pytest.approx(r.plant.plant.pumped_volume_ml, abs=2e-3)
        assert r.plant.plant.sensor_pressure_kpa > 0.5
        assert pump.state().motion == "idle"


def test_withdrawing_pulls_a_vacuum(transport, rig):
    r = rig(transport)
    with r.open() as pump:
        pump.configure_syringe(14.57, 10.0)
        pump.set_withdraw_rate(10.0)
        pump.withdraw()
        assert pump.last_prompt is hp.Prompt.WITHDRAWING
        # about 1 kPa per mL here: 0.8 mL leaves the cavity well below -0.5 kPa once stopped
        wait_for(lambda: pump.volumes().withdrawn_ml > 0.8, "0.8 mL withdrawn")
        pump.stop()
        assert pump.volumes().withdrawn_ml > 0.1 and r.plant.plant.sensor_pressure_kpa < -0.5


def test_status_flags_report_direction_and_run(transport, rig):
    r = rig(transport)
    with r.open() as pump:
        pump.set_infuse_rate(5.0)
        pump.infuse()
        state = pump.state()
        assert state.status.running and state.status.direction == "infuse"
        assert state.status.rate_ml_min == pytest.approx(5.0)
        pump.stop()
        assert not pump.state().status.running


def test_clear_volumes_clears_counters_and_a_stale_target(transport, rig):
    r = rig(transport)
    with r.open() as pump:
        pump.command("tvolume 0.01 ml")
        pump.set_infuse_rate(10.0)
        pump.infuse()
        wait_for(lambda: pump.state().target_reached, "the stale target to stop the run")
        assert r.twin.drives["a"].target_reached
        pump.clear_volumes()
        assert r.twin.drives["a"].target_ml is None and pump.volumes().infused_ml == 0.0
        pump.infuse()
        # past the old 0.01 mL target, and still running: the target is gone
        wait_for(lambda: pump.volumes().infused_ml > 0.03, "0.03 mL infused")
        assert pump.state().motion == "infusing"


def test_target_reached_prompt_is_reported(transport, rig):
    r = rig(transport)
    with r.open() as pump:
        pump.command("tvolume 0.02 ml")
        pump.set_infuse_rate(10.0)
        pump.infuse()
        state = wait_for(lambda: (lambda s: s if s.target_reached else None)(pump.state()),
                         "the 0.02 mL target")
        assert state.prompt is hp.Prompt.TARGET_REACHED


@pytest.mark.parametrize("axis", ["a", "b", "ab"])
def test_pump33dds_independent_axes(transport, rig, axis):
    r = rig(transport, condition="independent")
    with r.open(condition="independent", axis=axis) as pump:
        pump.configure_syringe(14.57, 10.0)
        pump.set_infuse_rate(6.0)
        pump.infuse()
        wait_for(lambda: all(pump.volumes().per_axis[a][0] > 0 for a in axis), "every axis to move")
        pump.stop()
        volumes = pump.volumes()
        moved = [n for n, d in r.twin.drives.items() if d.infused_ml > 0]
        assert moved == list(axis)
        assert set(volumes.per_axis) == set(axis)
        assert volumes.infused_ml == pytest.approx(sum(volumes.per_axis[a][0] for a in axis))
        # only drive a is plumbed into the plant
        assert (r.plant.plant.pumped_volume_ml > 0) == ("a" in axis)


def test_independent_condition_refuses_commands_without_axis(transport, rig):
    r = rig(transport, condition="independent")
    with r.open(condition="independent", axis="a") as pump:
        with pytest.raises(PumpCommandError) as error:
            pump.command("irun")
        assert error.value.kind == "argument"


def test_twin_condition_refuses_an_axis(transport, rig):
    r = rig(transport)
    with r.open() as pump:
        with pytest.raises(PumpCommandError, match="argument"):
            pump.command("irun a")
    with pytest.raises(PumpLimitError):
        with SerialLink("loop://") as link:
            UltraPump(link, condition="twin", axis="a")


def test_model33_full_cycle_with_estimated_volumes(transport, rig):
    r = rig(transport, Model33Twin, protocol="model33")
    with r.open() as pump:
        pump.configure_syringe(14.57, 10.0)
        pump.set_infuse_rate(10.0)
        pump.infuse()
        assert pump.state().motion == "infusing" and r.twin.direction == "INF"
        wait_for(lambda: r.plant.sync().pumped_volume_ml > 0.05, "0.05 mL pumped")
        pump.stop()
        volumes = pump.volumes()
        assert volumes.source == "estimated" and volumes.infused_ml > 0
        pump.set_withdraw_rate(0.05)
        pump.withdraw()
        assert pump.state().motion == "withdrawing" and r.twin.direction == "REF"
        pump.stop()
        with pytest.raises(PumpLimitError, match="no force"):
            pump.configure_syringe(14.57, 10.0, force_percent=50)


def test_model33_error_forms(transport, rig):
    r = rig(transport, Model33Twin, protocol="model33")
    with r.open() as pump:
        with pytest.raises(PumpCommandError) as error:
            pump.command("FOO")
        assert error.value.kind == "syntax"
        with pytest.raises(PumpCommandError) as error:
            pump.command("DIA 900")
        assert error.value.kind == "out_of_range"
        pump.set_infuse_rate(1.0)
        pump.infuse()
        with pytest.raises(PumpCommandError) as error:
            pump.command("DIR REF")
        assert error.value.kind == "not_now"


# ------------------------------------------------------------------ faults on the wire

def test_pump_falling_silent_mid_run_is_reported_lost_after_one_retry(transport, rig):
    r = rig(transport)
    with r.open() as pump:
        pump.set_infuse_rate(5.0)
        pump.infuse()
        r.twin.faults.silent = True
        seen = len(r.twin.commands_seen)
        with pytest.raises(DeviceLost, match="failed twice"):
            within(5, pump.state)
        assert pump.lost
        # the command, the wake-up CR, the command again
        assert r.twin.commands_seen[seen:] == ["status", "", "status"]
        r.twin.faults.silent = False
        assert pump.volumes().infused_ml > 0 and not pump.lost
    assert r.twin.drives["a"].running is None  # stopped on close once it answered again


def test_late_reply_past_timeout_is_lost_but_within_timeout_is_fine(transport, rig):
    r = rig(transport)
    with r.open() as pump:
        r.twin.faults.reply_delay_s = TIMEOUT_S / 4
        assert pump.identify().model == "pump33dds"
        r.twin.faults.reply_delay_s = TIMEOUT_S * 3
        with pytest.raises(DeviceLost):
            within(5, pump.identify)
        r.twin.faults.reply_delay_s = 0.0


@pytest.mark.parametrize("fault", ["garble_replies", "truncate_replies"])
def test_one_bad_reply_is_retried_two_are_lost(transport, rig, fault):
    r = rig(transport)
    with r.open() as pump:
        setattr(r.twin.faults, fault, 1)
        assert pump.identify().model == "pump33dds"
        setattr(r.twin.faults, fault, 5)
        with pytest.raises(DeviceLost):
            within(5, pump.identify)


def test_leaked_target_prompt_and_echo_are_tolerated(transport, rig):
    r = rig(transport)
    with r.open() as pump:
        pump.set_infuse_rate(2.0)
        r.twin.faults.leak_target_prompt = 3
        r.twin.faults.echo = True
        assert pump.set_infuse_rate(3.0) == pytest.approx(3.0)
        assert pump.volumes().infused_ml == 0.0


def test_pump_in_a_menu_is_reopened_by_a_bare_cr(transport, rig):
    r = rig(transport)
    with r.open() as pump:
        r.twin.faults.in_menu = True
        assert pump.identify().model == "pump33dds"
        assert not r.twin.faults.in_menu


def test_stall_stops_the_pump_and_runs_are_refused_until_cleared(transport, rig):
    plant = make_plant(time_scale=FAST, faults=Faults(stall_at_pumped_ml=0.05))
    r = rig(transport, plant=plant)
    with r.open() as pump:
        pump.set_infuse_rate(10.0)
        pump.infuse()
        wait_for(lambda: pump.state().stalled, "the stall")
        assert pump.stalled
        assert r.twin.drives["a"].running is None  # the driver stopped it
        with pytest.raises(PumpStalled):
            pump.infuse()
        pump.clear_stall()
        assert not pump.stalled
        pump.withdraw()  # away from the occlusion
        assert pump.state().motion == "withdrawing"


@pytest.mark.parametrize("fill_ml, run, limit, other", [
    (0.05, "infuse", "syringe empty", "withdraw"),      # refilling is allowed
    (9.95, "withdraw", "syringe full", "infuse"),       # emptying is allowed
])
def test_the_syringe_by_the_counters_refuses_to_run_past_empty_or_full(transport, rig, fill_ml,
                                                                       run, limit, other):
    r = rig(transport)
    with r.open() as pump:
        pump.configure_syringe(14.57, 10.0, fill_ml=fill_ml)
        pump.clear_volumes()
        getattr(pump, f"set_{run}_rate")(10.0)
        getattr(pump, run)()
        moved = "infused_ml" if run == "infuse" else "withdrawn_ml"
        wait_for(lambda: getattr(pump.volumes(), moved) >= 0.05, f"0.05 mL {moved}")
        pump.stop()
        with pytest.raises(PumpLimitError, match=limit):
            getattr(pump, run)()
        getattr(pump, f"set_{other}_rate")(1.0)
        getattr(pump, other)()


def test_leaving_the_with_block_on_an_exception_stops_the_pump(transport, rig):
    r = rig(transport)
    with pytest.raises(RuntimeError):
        with r.open() as pump:
            pump.set_infuse_rate(5.0)
            pump.infuse()
            assert r.twin.drives["a"].running == "infuse"
            raise RuntimeError("controller crashed")
    assert r.twin.drives["a"].running is None
    assert not pump.link.is_open


def test_failed_open_closes_the_port(transport, rig):
    r = rig(transport)
    r.twin.faults.silent = True
    port = r.port if transport == "direct" else pty_serial(r.port)
    with pytest.raises(DeviceLost, match="no Harvard pump answered"):
        within(10, open_pump, port, "auto", timeout_s=TIMEOUT_S)
    assert not port.is_open



@pytest.mark.parametrize("style", ["digits", "colon"])
def test_daisy_chain_address_prefixes_reach_only_that_pump(transport, rig, style):
    r = rig(transport, address=7)
    with r.open(address=7, address_style=style) as pump:
        assert pump.identify().model == "pump33dds"
        pump.set_infuse_rate(2.0)
        assert r.twin.drives["a"].infuse_ml_min == pytest.approx(2.0)
    with pytest.raises(DeviceLost):
        r.open(address=8, address_style=style)  # nobody at 8: silence, then lost


def test_poll_mode_xon_ends_replies(transport, rig):
    r = rig(transport, poll_mode=True)
    with r.open() as pump:
        assert pump.set_infuse_rate(4.0) == pytest.approx(4.0)
        assert pump.state().prompt is hp.Prompt.IDLE


def test_parameter_commands_off_the_quick_start_screen_are_errors(transport, rig):
    r = rig(transport, quick_start=False)
    with r.open() as pump:
        with pytest.raises(PumpCommandError, match="Quick Start"):
            pump.set_infuse_rate(4.0)
        pump.infuse()  # running is still allowed
        assert pump.state().motion == "infusing"


def test_model33_stall_prompt_latches_until_cleared(transport, rig):
    plant = make_plant(time_scale=FAST, faults=Faults(stall_at_pumped_ml=0.05))
    r = rig(transport, Model33Twin, protocol="model33", plant=plant)
    with r.open() as pump:
        pump.set_infuse_rate(10.0)
        pump.infuse()
        wait_for(lambda: pump.state().stalled, "the stall")
        assert pump.stalled
        with pytest.raises(PumpStalled):
            pump.infuse()
        pump.clear_stall()
        pump.set_withdraw_rate(10.0)
        pump.withdraw()
        assert pump.state().motion == "withdrawing"


def test_rate_is_checked_against_the_pumps_range_even_without_configure(transport, rig):
    r = rig(transport)
    r.twin.drives["a"].diameter_mm = 3.0  # set on the keypad: maximum about 1.1 mL/min
    with r.open() as pump:
        with pytest.raises(PumpLimitError, match="pump's range"):
            pump.set_infuse_rate(5.0)
        assert pump.set_infuse_rate(1.0) == pytest.approx(1.0)


def test_model33_in_its_keypad_menu_is_lost_until_the_menu_is_left(transport, rig):
    r = rig(transport, Model33Twin, protocol="model33")
    with r.open() as pump:
        r.twin.faults.in_menu = True
        with pytest.raises(DeviceLost):
            within(5, pump.identify)
        r.twin.faults.in_menu = False
        assert pump.identify().text == "33V2.0"
