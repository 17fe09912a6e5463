"""The project's pump driver against a twin set to each reply form the manuals document.

Where the manuals differ (status with five flags in the PHD ULTRA manual, six in the Legato
manuals; a pump at address 0 that prefixes nothing or `00:`; `ver` in the fixed form real
pumps print), the twin takes the form as a setting and the driver must read every one.
"""
import pytest

from muaori_ros.drivers import harvard_protocol as hp
from muaori_ros.drivers.harvard_pump import open_pump
from sim_driver.pump_twin import UltraPumpTwin
from tests.twin_rig import SETTLE_S, TIMEOUT_S, make_plant, port_for, within

FORMS = [  # (model, status flags, address, address0_replies, address style, version text)
    ("elite", 6, 0, "bare", "auto", None),
    ("elite", 6, 0, "prefixed", "auto", None),
    ("elite", 6, 1, "bare", "digits", None),
    ("elite", 6, 12, "bare", "colon", "11 PICO PLUS ELITE 3.0.7"),
    ("phd_ultra", 5, 0, "bare", "auto", None),
    ("phd_ultra", 5, 3, "bare", "colon", None),
    ("pump33dds", 6, 0, "prefixed", "auto", None),
    ("pump33dds", 5, 7, "bare", "digits", None),
]


@pytest.mark.parametrize("transport", ["direct", "pty"])
@pytest.mark.parametrize("model, flags, address, address0, style, version", FORMS)
def test_driver_reads_every_documented_reply_form(transport, model, flags, address, address0,
                                                  style, version):
    plant = make_plant(time_scale=40.0)
    twin = UltraPumpTwin(plant, model=model, address=address, status_flags=flags,
                         address0_replies=address0, version_text=version)
    with port_for(twin, transport) as (port, _server):
        with within(5, open_pump, port, "ultra", address=address, address_style=style,
                    timeout_s=TIMEOUT_S, settle_s=SETTLE_S) as pump:
            assert pump.identity.model == model and pump.identity.text == twin.version_text.strip()
            assert pump.identity.firmware == twin.version_text.split()[-1]
            pump.configure_syringe(14.57, 10.0)
            low, high = pump.infuse_range_ml_min
            true_low, true_high = twin.drives["a"].rate_range_ml_min()
            assert true_low <= low < high <= true_high  # shown inward
            # the shown limits can be set back as they are
            assert pump.set_infuse_rate(min(high, pump.limits.max_rate_ml_min)) > 0
            assert pump.set_withdraw_rate(low) == pytest.approx(low, rel=1e-4)
            pump.set_infuse_rate(2.0)
            pump.infuse()
            state = pump.state()
            assert state.motion == "infusing" and not state.stalled
            assert state.status.direction == state.status.direction_port == "infuse"
            assert len(state.status.flags) == flags
            assert state.status.running is (True if flags == 6 else None)
            assert state.status.rate_ml_min == pytest.approx(2.0)
            pump.stop()
            idle = pump.state()
            assert idle.motion == "idle" and idle.status.running is not True
            assert pump.volumes().infused_ml > 0


def test_driver_reads_the_elite_manuals_forms():
    """Elite User's Manual 5420-002: the status clock (p. 58), Argument errors (p. 53), a
    stalled pump's Command error to irun (p. 53), pl/min to ml/min limits (p. 56), the
    diameter range (p. 8 and the pump's metrics). The plant runs a millionth of the wall's
    pace, and the test moves it on by shifting the clock (the port's timeouts stay real)."""
    from muaori_ros.drivers.errors import PumpCommandError, PumpLimitError, PumpStalled
    from sim_driver.direct_port import DirectPort
    from sim_driver.parameters import Faults
    from sim_driver.realtime import RealTimePlant

    import time

    shift, pace = [0.0], 1e-6

    def clock():
        return time.monotonic() + shift[0]

    def plant_runs(seconds):
        shift[0] += seconds / pace

    plant = RealTimePlant(make_plant(faults=Faults(stall_at_pumped_ml=0.2)).plant, pace,
                          clock=clock)
    twin = UltraPumpTwin(plant, model="elite")
    port = DirectPort(twin, clock=clock)
    with within(5, open_pump, port, "ultra", timeout_s=TIMEOUT_S, settle_s=SETTLE_S) as pump:
        assert pump.identity.model == "elite" and pump.identity.text == "11 Elite 3.0.4"
        sent = len(twin.commands_seen)
        with pytest.raises(PumpLimitError, match="0.1 to 33 mm"):
            pump.configure_syringe(40.0, 60.0)
        assert len(twin.commands_seen) == sent          # refused before sending
        pump.configure_syringe(14.427, 10.0)
        assert pump.infuse_range_ml_min == pytest.approx((25.030e-6, 25.992), rel=1e-4)
        assert twin.commands_seen[-2:] == ["irate lim", "wrate lim"]
        assert pump.set_withdraw_rate(pump.infuse_range_ml_min[0]) == \
            pytest.approx(25.030e-6, rel=1e-4)
        assert twin.commands_seen[-2] == "wrate 25.03 n/m"   # p. 56's unit letters
        with pytest.raises(PumpCommandError) as error:
            pump.command("diameter 40")
        assert (error.value.kind, error.value.argument) == ("argument", "40")
        pump.set_infuse_rate(6.0)
        pump.clear_volumes()
        pump.infuse()
        plant_runs(1.2345)                               # 0.12 mL of the 0.2 before the stall
        state = pump.state()
        assert state.motion == "infusing"
        assert state.status.time_s == pytest.approx(1.234)   # whole ms of 1/56,000,000 s
        assert state.status.time_raw == 1234 * 56_000
        plant_runs(2.0)                                  # past the occlusion at 0.2 mL
        with pytest.raises(PumpStalled, match="refused irun"):
            pump.infuse()                                # Command error, `*` prompt
        assert pump.stalled and twin.drives["a"].running is None


def test_the_pump_on_usb_is_reached_without_its_address():
    # Elite manual p. 52: on USB a pump with a nonzero address answers commands without one,
    # prefixing its address; the driver at address 0 (no prefix) takes it and says which
    twin = UltraPumpTwin(make_plant(time_scale=40.0), model="elite", address=3)
    with port_for(twin, "direct") as (port, _server):
        with within(5, open_pump, port, "ultra", timeout_s=TIMEOUT_S,
                    settle_s=SETTLE_S) as pump:
            assert pump.identity.model == "elite" and pump.reply_address == 3
            assert pump.set_infuse_rate(2.0) == pytest.approx(2.0)
            assert twin.commands_seen[-1] == "irate"          # sent without a prefix
