"""A partial line left on a pump's port (bytes without the CR that ends a command) must not
garble the next identification: the driver ends it with a bare CR first. Over a real
pseudo-terminal, as `hw check` with swapped ports leaves it: the sensor reader sends the
bridge's header request, `?` LF, to the pump."""
import pytest

from muaori_ros.drivers.asdx_bridge import HEADER_REQUEST
from muaori_ros.drivers.harvard_pump import open_pump
from sim_driver.pump_twin import Model33Twin, UltraPumpTwin
from tests.twin_rig import SETTLE_S, TIMEOUT_S, make_plant, port_for, pty_serial, within


def leave_a_partial_line(path, data=HEADER_REQUEST):
    port = pty_serial(path)
    port.write(data)
    port.flush()
    port.close()


@pytest.mark.parametrize("twin_kind, protocol, model, dialect", [
    (UltraPumpTwin, "auto", "pump33dds", "ultra"),
    (UltraPumpTwin, "ultra", "pump33dds", "ultra"),
    (Model33Twin, "model33", "model33", "model33")])
def test_a_partial_line_on_the_port_does_not_change_what_the_pump_is_taken_for(
        twin_kind, protocol, model, dialect):
    twin = twin_kind(make_plant())
    with port_for(twin, "pty") as (path, _):
        leave_a_partial_line(path)
        with within(10, open_pump, path, protocol, timeout_s=TIMEOUT_S, settle_s=SETTLE_S) as pump:
            assert pump.identity.model == model and pump.dialect.name == dialect
            assert pump.identity.text == within(5, pump.identify).text   # and again, unchanged
        assert twin.commands_seen[0].endswith("?")  # the partial line reached the twin, ended


def test_without_the_bare_cr_the_partial_line_garbles_ver(monkeypatch):
    """The failure the bare CR prevents, shown on the same twin: `?` LF `ver` is one unknown
    command, so an auto-detecting driver falls back to the Model 33 set."""
    from muaori_ros.drivers import harvard_pump
    monkeypatch.setattr(harvard_pump._HarvardPump, "_bare_cr", lambda self: None)
    twin = UltraPumpTwin(make_plant())
    with port_for(twin, "pty") as (path, _):
        leave_a_partial_line(path)
        with within(10, open_pump, path, "auto", timeout_s=TIMEOUT_S, settle_s=SETTLE_S) as pump:
            assert pump.dialect.name == "model33"
