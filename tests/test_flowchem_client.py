"""A client that labs use, flowchem's Elite11 driver, against the pump twin over a real PTY.

flowchem (PyPI) drives Harvard Apparatus Pump 11 Elites in chemistry labs; its reply parser,
limit clamping and `metrics`/`crate`/`VER` readers were written against real pumps, so every
call it exposes must work on the twin as it would on the pump. flowchem needs Python 3.11.
flowchem's reads are timed, not framed: a reply must start within its serial timeout and ends
on a quiet time of the same length (0.1 s by default, waited twice per command). The test
gives it 0.4 s, eighty times the twin's 5 ms service tick, so that a loaded machine does not
cut a reply; this costs about 0.8 s per command.
"""
import asyncio
import sys

import pytest

if sys.version_info < (3, 11):
    pytest.skip("flowchem requires Python 3.11", allow_module_level=True)

from flowchem.devices.harvardapparatus._pumpio import HarvardApparatusPumpIO  # noqa: E402
from flowchem.devices.harvardapparatus.elite11 import Elite11  # noqa: E402

from sim_driver.pty_link import PtyServer  # noqa: E402
from sim_driver.pump_twin import UltraPumpTwin  # noqa: E402
from tests.twin_rig import make_plant  # noqa: E402

pytestmark = pytest.mark.slow   # timed serial reads: tens of seconds of wall clock
QUIET_S = 0.4


def serve(address, **options):
    twin = UltraPumpTwin(make_plant(time_scale=40.0), model="elite", address=address, **options)
    return twin, PtyServer(twin).start()


async def exercise(pump: Elite11, twin: UltraPumpTwin, every_call: bool) -> None:
    await pump.initialize()  # stop, diameter, svolume, force, VER, cvolume, ctvolume
    assert [c.split()[0].lower() for c in twin.commands_seen[:7]] == \
        ["stp", "diameter", "svolume", "force", "ver", "cvolume", "ctvolume"]
    assert [type(c).__name__ for c in pump.components] == ["Elite11PumpWithdraw"]
    assert await pump.version() == "11 ELITE I/W Single 3.0.4"
    assert pump._parse_version(await pump.version()) == (3, 0, 4)
    assert await pump.get_syringe_diameter() == "14.567 mm"
    assert await pump.get_syringe_volume() == "10 ml"
    await pump.set_force(45)
    assert await pump.get_force() == 45
    info = await pump.pump_info()
    assert (info.pump_type, info.pump_description, info.infuse_only) == \
        ("Pump 11", "11 ELITE I/W Single", False)
    if not every_call:
        return

    # rates beyond the range are clamped to the shown limits, which the pump then accepts
    low, high = twin.drives["a"].rate_range_ml_min()
    await pump.set_flow_rate("500 ml/min")
    assert low <= twin.drives["a"].infuse_ml_min <= high
    assert await pump.get_flow_rate() == pytest.approx(high, rel=1e-4)
    await pump.set_withdrawing_flow_rate("1 pl/min")
    assert await pump.get_withdrawing_flow_rate() == pytest.approx(low, rel=1e-4)

    await pump.set_flow_rate("2 ml/min")
    await pump.set_withdrawing_flow_rate("1.5 ml/min")
    assert await pump.get_current_flow_rate() == 0.0
    await pump.infuse()
    assert await pump.is_moving() and not await pump.is_idle()
    assert await pump.get_current_flow_rate() == pytest.approx(2.0)
    await pump.stop()
    assert await pump.is_idle()
    await pump.withdraw()
    assert await pump.get_current_flow_rate() == pytest.approx(-1.5)
    await pump.stop()

    # the component API: infuse a target volume and wait for the pump to stop at it
    component = pump.components[0]
    assert component.is_withdrawing_capable()
    await component.infuse(rate="3 ml/min", volume="0.02 ml")
    assert await component.get_flowrate() == pytest.approx(3.0) or twin.drives["a"].target_reached
    await asyncio.wait_for(pump.wait_until_idle(), timeout=30)
    assert twin.drives["a"].target_reached and twin.drives["a"].infused_ml >= 0.02
    await component.withdraw(rate="1 ml/min", volume="0.01 ml")
    await asyncio.wait_for(pump.wait_until_idle(), timeout=30)
    assert twin.drives["a"].withdrawn_ml >= 0.01
    await component.stop()
    assert twin.drives["a"].running is None


@pytest.mark.parametrize("address, options, every_call", [
    (1, {}, True),                                 # every call, at address 1
    (0, {"address0_replies": "prefixed"}, False),  # flowchem insists on `00` at address 0
])
def test_flowchem_elite11_driver_works_against_the_twin(address, options, every_call):
    twin, server = serve(address, **options)
    try:
        io = HarvardApparatusPumpIO(server.path, timeout=QUIET_S)
        pump = Elite11(io, syringe_diameter="14.567 mm", syringe_volume="10 ml", address=address)
        try:
            asyncio.run(exercise(pump, twin, every_call))
        finally:
            io._serial.close()
    finally:
        server.close()
    assert twin.rejected == []  # flowchem reads errors only on a reply's last line: look here


def test_flowchem_finds_a_usb_pump_address_by_itself():
    # Legato 200 manual: on USB a pump with a nonzero address answers commands without one
    twin, server = serve(1, answers_unaddressed=True)
    try:
        io = HarvardApparatusPumpIO(server.path, timeout=QUIET_S)
        try:
            assert io.autodiscover_address() == 1
        finally:
            io._serial.close()
    finally:
        server.close()
