"""A client that labs use, flowchem's Elite11 driver, against the Pump 11 Elite twin over real PTYs.

flowchem (PyPI) drives Harvard Apparatus Pump 11 Elites in chemistry labs; its reply parser,
limit clamping and `metrics`/`crate`/`VER` readers were written against real pumps. The
twin answers as the Elite's manual says (5420-002 Rev C) and is not bent to flowchem, so
these tests state what flowchem can do against a manual-conformant pump and where it cannot:

- every call works at a nonzero address, with the replies flowchem recorded from a real pump
  (`reply_forms="recorded"`: `ver` `11 ELITE I/W Single 3.0.4`, `svolume` `10 ml`);
- with the manual's `ver` (` 11 Elite 3.0.4`, no `I/W`) flowchem takes the pump for one that
  only infuses;
- at address 0 the manual's pump prefixes nothing (p. 52) and flowchem's reply parser, which
  wants two address digits on every line, fails on the first reply (a pump that prefixed
  `00:`, `address0_replies="prefixed"`, would suit it);
- flowchem looks for errors only on a reply's last line, the prompt, so an `Argument error`
  reply (p. 53) passes unnoticed (the twin's `rejected` list shows it).

flowchem's reads are timed, not framed: a reply must start within its serial timeout and ends
on a quiet time of the same length (0.1 s by default, waited twice per command). The test
gives it 0.4 s, eighty times the twin's 5 ms service tick, so that a loaded machine does not
cut a reply; that costs about 0.8 s per command, so the groups of calls run at once, each on
its own twin and PTY (flowchem's port I/O runs in a thread per port). flowchem needs
Python 3.11.
"""
import asyncio
import sys

import pytest

if sys.version_info < (3, 11):
    pytest.skip("flowchem requires Python 3.11", allow_module_level=True)

from flowchem.devices.harvardapparatus._pumpio import HarvardApparatusPumpIO  # noqa: E402
from flowchem.devices.harvardapparatus.elite11 import Elite11  # noqa: E402
from flowchem.devices.harvardapparatus.elite11_pump import Elite11PumpWithdraw  # noqa: E402

from sim_driver.pty_link import PtyServer  # noqa: E402
from sim_driver.pump_twin import UltraPumpTwin  # noqa: E402
from tests.twin_rig import make_plant  # noqa: E402

pytestmark = pytest.mark.slow   # timed serial reads: seconds of wall clock
QUIET_S = 0.4


class Rig:
    """An Elite twin on its own plant and PTY, and flowchem's Elite11 on it."""

    def __init__(self, address=1, **options):
        # quasi-static: eleven twins serve at once, and flowchem needs no tube dynamics
        self.twin = UltraPumpTwin(make_plant(time_scale=40.0, mode="quasi-static"),
                                  model="elite", address=address, **options)
        self.server = PtyServer(self.twin).start()
        self.io = HarvardApparatusPumpIO(self.server.path, timeout=QUIET_S)
        self.pump = Elite11(self.io, syringe_diameter="14.567 mm", syringe_volume="10 ml",
                            address=address)

    def close(self):
        self.io._serial.close()
        self.server.close()


async def initialize_and_identity(rig):
    pump, twin = rig.pump, rig.twin
    await pump.initialize()  # stop, diameter, svolume, force, VER, cvolume, ctvolume
    assert [c.split()[0].lower() for c in twin.commands_seen] == \
        ["stp", "diameter", "svolume", "force", "ver", "cvolume", "ctvolume"]
    assert [type(c).__name__ for c in pump.components] == ["Elite11PumpWithdraw"]
    assert await pump.version() == "11 ELITE I/W Single 3.0.4"
    assert pump._parse_version(await pump.version()) == (3, 0, 4)
    assert twin.rejected == []


async def settings(rig):
    pump, twin = rig.pump, rig.twin
    assert await pump.get_syringe_diameter() == "14.5700 mm"   # manual p. 55: #.#### mm
    assert await pump.get_syringe_volume() == "10 ml"          # as flowchem records it
    await pump.set_force(45)
    assert await pump.get_force() == 45
    info = await pump.pump_info()
    assert (info.pump_type, info.pump_description, info.infuse_only) == \
        ("Pump 11", "11 ELITE I/W Single", False)
    assert twin.rejected == []
    # the pump refuses a force of 500 % with an Argument error; flowchem does not notice
    await pump.set_force(500)
    assert await pump.get_force() == 45
    assert [(kind, reason) for _, kind, reason in twin.rejected] == [("argument", "Out of range")]


async def rate_limits(rig):
    pump, twin = rig.pump, rig.twin
    # rates beyond the range are clamped to the shown limits, which the pump then accepts
    low, high = twin.drives["a"].rate_range_ml_min()
    await pump.set_flow_rate("500 ml/min")
    assert low <= twin.drives["a"].infuse_ml_min <= high
    assert await pump.get_flow_rate() == pytest.approx(high, rel=1e-4)
    await pump.set_withdrawing_flow_rate("1 pl/min")
    assert await pump.get_withdrawing_flow_rate() == pytest.approx(low, rel=1e-4)
    assert twin.rejected == []


async def infuse_and_stop(rig):
    pump, twin = rig.pump, rig.twin
    await pump.set_flow_rate("2 ml/min")
    assert await pump.get_current_flow_rate() == 0.0
    await pump.infuse()
    assert await pump.is_moving()
    assert await pump.get_current_flow_rate() == pytest.approx(2.0)
    await pump.stop()
    assert await pump.is_idle()
    assert twin.rejected == []


async def withdraw_and_stop(rig):
    pump, twin = rig.pump, rig.twin
    await pump.set_withdrawing_flow_rate("1.5 ml/min")
    await pump.withdraw()
    assert await pump.get_current_flow_rate() == pytest.approx(-1.5)
    await pump.stop()
    assert twin.drives["a"].running is None and twin.rejected == []


async def infuse_a_target_volume(rig):
    # the component initialize() adds for an I/W pump, without initialize's seven commands
    component = Elite11PumpWithdraw("pump", rig.pump)
    await component.infuse(rate="3 ml/min", volume="0.02 ml")
    await asyncio.wait_for(rig.pump.wait_until_idle(), timeout=30)
    drive = rig.twin.drives["a"]
    assert drive.target_reached and drive.infused_ml >= 0.02 and drive.running is None
    assert rig.twin.rejected == []


async def withdraw_a_target_volume(rig):
    component = Elite11PumpWithdraw("pump", rig.pump)
    assert component.is_withdrawing_capable()
    await component.withdraw(rate="1 ml/min", volume="0.01 ml")
    await asyncio.wait_for(rig.pump.wait_until_idle(), timeout=30)
    assert rig.twin.drives["a"].withdrawn_ml >= 0.01
    await component.stop()
    assert rig.twin.drives["a"].running is None and rig.twin.rejected == []


async def manual_version_reads_as_infuse_only(rig):
    await rig.pump.initialize()
    assert rig.pump.pump_io is rig.io and await rig.pump.version() == " 11 Elite 3.0.4"
    assert [type(c).__name__ for c in rig.pump.components] == ["Elite11PumpOnly"]


async def address_zero_with_a_prefix(rig):
    # a pump at address 0 that prefixed `00:` (not the manual's form) would suit flowchem
    await rig.pump.initialize()
    assert await rig.pump.version() == "11 ELITE I/W Single 3.0.4" and rig.twin.rejected == []


async def address_zero_is_unreadable(rig):
    # its parser asserts three characters a line, then reads two address digits: a bare `:`
    # prompt fails the first (or, under python -O, the second as a ValueError)
    with pytest.raises((AssertionError, ValueError)):
        await rig.pump.initialize()
    assert [c.strip() for c in rig.twin.commands_seen] == ["stp"] and rig.twin.rejected == []


async def finds_the_usb_address(rig):
    # manual p. 52: on USB a pump with a nonzero address answers commands without one
    assert await asyncio.to_thread(rig.io.autodiscover_address) == 1


RECORDED = dict(reply_forms="recorded")
GROUPS = [(initialize_and_identity, RECORDED), (settings, RECORDED), (rate_limits, RECORDED),
          (infuse_and_stop, RECORDED), (withdraw_and_stop, RECORDED),
          (infuse_a_target_volume, RECORDED), (withdraw_a_target_volume, RECORDED),
          (manual_version_reads_as_infuse_only, {}),
          (address_zero_is_unreadable, dict(address=0)),
          (address_zero_with_a_prefix, dict(address=0, address0_replies="prefixed", **RECORDED)),
          (finds_the_usb_address, {})]


async def run_group(group, options):
    rig = Rig(**options)
    try:
        await group(rig)
    finally:
        rig.close()


def test_what_flowchems_elite11_driver_can_do_against_the_manuals_pump():
    async def every_group():
        return await asyncio.gather(*(run_group(g, o) for g, o in GROUPS),
                                    return_exceptions=True)
    outcomes = asyncio.run(every_group())
    failed = [(group.__name__, outcome) for (group, _), outcome in zip(GROUPS, outcomes)
              if outcome is not None]
    if failed:
        name, error = failed[0]
        raise AssertionError(f"{len(failed)} of {len(GROUPS)} groups failed; first: "
                             f"{name}: {error!r}") from error
