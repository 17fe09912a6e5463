"""The pump twins themselves: any command line gets one well-formed reply, never a crash."""
import pytest
from hypothesis import given, settings, strategies as st

from muaori_ros.drivers import harvard_protocol as hp
from sim_driver.pump_twin import Model33Twin, UltraPumpTwin
from tests.twin_rig import make_plant

WORDS = st.sampled_from(["ver", "irate", "wrate", "lim", "irun", "wrun", "stop", "status", "a", "b",
                         "ab", "10", "-3", "1e9", "ml/min", "u/m", "tvolume", "ctvolume", "diameter",
                         "RUN", "STP", "RAT", "DIA", "DIR", "INF", "REF", "REV", "MOD", "PAR", "ON",
                         "VER", "SAV", "MM", "UM", "@irun", " ", "\xff", "force", "svolume", "ml",
                         "metrics", "crate", "poll", "echo", "on", "off", "baud", "9600",
                         "address", "version", "rrun", "run", "ttime", "itime", "ctime",
                         "iramp", "input", "output", "1", "high", "max", "min", "99"])
TEXT = st.text(alphabet=st.characters(blacklist_characters="\r\n"), max_size=8)


@pytest.fixture(scope="module")
def plant():
    return make_plant()


@settings(max_examples=200, deadline=None)
@given(words=st.lists(st.one_of(WORDS, TEXT), max_size=6),
       kind=st.sampled_from(["twin", "independent", "elite", "model33"]))
def test_twins_answer_any_command_line_with_one_well_formed_reply(plant, words, kind):
    if kind == "model33":
        twin, dialect = Model33Twin(plant), hp.MODEL33
    elif kind == "elite":
        twin, dialect = UltraPumpTwin(plant, model="elite"), hp.ULTRA
    else:
        twin, dialect = UltraPumpTwin(plant, condition=kind), hp.ULTRA
    line = " ".join(words)
    twin.feed(line.encode("utf-8", "replace") + b"\r", 0.0)
    out = twin.tick(0.0)
    twin.feed(b"stop\r" if kind != "model33" else b"STP\r", 0.0)  # leave the shared plant still
    twin.tick(0.0)
    if not out:  # silence only for a line addressed to another pump on the chain
        assert line[:1].isdigit()
        return
    assert hp.reply_end(out, dialect)[0], out
    reply = hp.parse_reply(out, dialect)
    assert reply.prompt is not None


# --------------------------------------------------------------------------------------------
# The Pump 11 Elite twin row by row against its User's Manual (publication 5420-002 Rev C):
# each test names the page it follows. Byte level, on a plant driven by a test clock.

class EliteRig:
    """An Elite twin on a plant whose wall clock the test sets (one plant second a second)."""

    def __init__(self, address=0, **options):
        from muaori_ros.model.actuator import Actuator
        from muaori_ros.model.design import load_design
        from muaori_ros.model.library import load_library
        from muaori_ros.paths import config_dir
        from sim_driver.plant import Plant, PlantParameters
        from sim_driver.realtime import RealTimePlant
        faults = options.pop("plant_faults", None)
        actuator = Actuator(load_design("paper_2unit", config_dir() / "designs"), load_library(None))
        parameters = PlantParameters(**({"faults": faults} if faults else {}))
        self.now = 0.0
        self.plant = RealTimePlant(Plant(actuator, parameters, seed=1), 1.0, clock=lambda: self.now)
        self.twin = UltraPumpTwin(self.plant, model="elite", address=address, **options)

    def ask(self, line: str, after_s: float = 0.0) -> bytes:
        self.now += after_s
        self.twin.feed(line.encode("ascii") + b"\r", self.now)
        return self.twin.tick(self.now)

    def lines(self, line: str, after_s: float = 0.0) -> list[str]:
        reply = hp.parse_reply(self.ask(line, after_s), hp.ULTRA)
        assert reply.error is None, reply.error
        return list(reply.lines)

    def error(self, line: str) -> hp.ErrorReply:
        reply = hp.parse_reply(self.ask(line), hp.ULTRA)
        assert reply.error is not None, reply
        return reply.error


@pytest.fixture
def elite():
    return EliteRig()


def test_p58_status_counts_time_in_cycles_of_a_56_mhz_clock(elite):
    elite.ask("irate 5 m/m")
    elite.ask("irun")
    [line] = elite.lines("status", after_s=1.2345)
    rate, time_raw, volume, flags = line.split()
    assert int(time_raw) == 1234 * 56_000        # whole milliseconds, 56,000 cycles each
    assert flags == "I...I." and int(rate) == round(5 / 60 * 1e12)
    status = hp.parse_status(line, hp.status_clock_s("elite", 6))
    assert status.time_s == pytest.approx(1.234) and status.running
    assert status.volume_ml == pytest.approx(elite.twin.drives["a"].infused_ml, abs=1e-12)
    # all three values are for the current direction
    elite.ask("stop")
    elite.ask("wrun")
    _, time_raw, volume, flags = elite.lines("status", after_s=0.5)[0].split()
    assert int(time_raw) == 500 * 56_000 and flags.startswith("W")
    assert int(volume) == round(elite.twin.drives["a"].withdrawn_ml * 1e12)


def test_p53_an_argument_out_of_range_is_an_argument_error(elite):
    assert elite.ask("diameter 40") == b"\nArgument error: 40\r\n   Out of range\r\n:"
    assert elite.error("irate 1000 m/m") == hp.ErrorReply("argument", "1000", "Out of range")
    assert elite.error("force 101").kind == "argument"
    # a missing argument is not named
    assert elite.error("irate 5") == hp.ErrorReply("argument", "", "Rate and units required")
    assert elite.error("frobnicate") == hp.ErrorReply("command", "", "Unknown command")


def test_p56_irate_and_wrate_take_max_min_and_lim(elite):
    elite.ask("diameter 14.427")
    elite.ask("irate max")
    elite.ask("wrate min")
    drive = elite.twin.drives["a"]
    low, high = drive.rate_range_ml_min()
    assert (drive.infuse_ml_min, drive.withdraw_ml_min) == (high, low)
    [limits] = elite.lines("irate lim")
    assert hp.parse_rate_limits(limits) == pytest.approx((low, high), rel=1e-4)
    assert limits.endswith(" to 25.992 ml/min") and limits.split()[1] == "nl/min"
    assert elite.lines("wrate lim") == [limits]


def test_p53_p54_poll_echo_and_baud_are_settings(elite):
    assert elite.lines("poll") == ["Polling mode is OFF"]
    elite.ask("poll on")
    assert elite.ask("poll").endswith(b":\x11")          # p. 52: an XON after the prompt
    elite.ask("poll off")
    assert elite.lines("echo") == ["Echo is OFF"]
    elite.ask("echo on")
    assert elite.ask("echo").startswith(b"echo\r\nEcho is ON")
    elite.ask("echo off")
    assert elite.lines("baud") == ["115200 baud"]
    elite.ask("baud 19200")
    assert elite.lines("baud") == ["19200 baud"]
    assert elite.error("baud 1234") == hp.ErrorReply("argument", "1234", "Invalid baud rate")


def test_p53_address_answers_pump_address_is_and_sets_the_address(elite):
    assert elite.lines("address") == ["Pump address is 0"]
    assert elite.lines("addr") == ["Pump address is 0"]          # p. 52: four letters do
    assert elite.ask("address 7") == b"\n07:"
    assert elite.ask("7address") == b"\n07:Pump address is 7\r\n07:"


def test_p55_version_answers_firmware_rtos_and_address():
    rig = EliteRig(address=12)
    firmware, rtos, address = rig.lines("12version")
    assert firmware.split() == ["Firmware:", "v3.0.4"]
    assert rtos.startswith("RTOS:") and "FreeRTOS v" in rtos and "(http://www.freertos.org)" in rtos
    assert address == "Pump address: 12"
    assert rig.ask("12version").startswith(b"\n12:Firmware:")    # p. 52: every line prefixed


def test_p52_on_usb_a_command_without_the_address_is_answered():
    rig = EliteRig(address=3)
    assert rig.ask("ver") == b"\n03: 11 Elite 3.0.4\r\n03:"
    assert rig.ask("4ver") == b""                                 # another pump's command
    assert EliteRig(address=3, answers_unaddressed=False).ask("ver") == b""   # on RS-485


def test_p53_irun_while_stalled_is_a_command_error():
    from sim_driver.parameters import Faults
    rig = EliteRig(plant_faults=Faults(stall_at_pumped_ml=0.01))
    rig.ask("irate 10 m/m")
    rig.ask("irun")
    assert rig.ask("status", after_s=1.0).endswith(b"*")
    assert rig.ask("irun") == b"\nCommand error:\r\n   Pump stalled\r\n*"
    rig.ask("stop")
    assert rig.ask("wrun") == b"\n<"


def test_p8_diameter_and_rate_limits_are_the_specifications(elite):
    assert elite.error("diameter 40").kind == "argument"
    assert elite.ask("diameter 33") == b"\n:"                   # the largest the pump takes
    drive = elite.twin.drives["a"]
    assert drive.rate_range_ml_min()[1] == pytest.approx(136.0, rel=1e-3)   # not 201
    for diameter_mm, rate_ml_min, end in ((14.427, 25.99, 1), (26.594, 88.28, 1),
                                          (0.103, 1.28e-9, 0)):
        # p. 8: 10 ml and 60 ml syringes (Becton Dickinson, p. 59) and 0.5 ul (Hamilton)
        elite.ask(f"diameter {diameter_mm}")
        shown = hp.parse_rate_limits(elite.lines("irate lim")[0])[end]
        assert shown == pytest.approx(rate_ml_min, rel=5e-3 if end == 0 else 1e-3)


@pytest.mark.parametrize("forms, text", [("manual", " 11 Elite 3.0.4"),
                                         ("recorded", "11 ELITE I/W Single 3.0.4")])
def test_p55_ver_answers_the_manuals_form_or_the_recorded_one(forms, text):
    rig = EliteRig(**({} if forms == "manual" else {"reply_forms": forms}))
    assert rig.ask("ver") == f"\n{text}\r\n:".encode()
    identity = hp.parse_identity(rig.lines("ver"))
    assert identity.model == "elite" and identity.firmware == "3.0.4"
    volume = rig.lines("svolume")[0]                             # p. 56: #.#### ml
    assert volume == ("10.0000 ml" if forms == "manual" else "10 ml")
    assert rig.lines("diameter") == ["14.5700 mm"]               # p. 55: #.#### mm, both


@pytest.mark.parametrize("model", ["pump33dds", "elite", "phd_ultra"])
def test_each_model_runs_at_its_fastest_with_its_largest_syringe(plant, model):
    """The plant's flow limit is the models' (pump_models.fastest_rate_ml_min): a Pump 33 DDS
    twin at 40 mm offered 201 mL/min beside the plant's 200 and stopped with a traceback."""
    twin = UltraPumpTwin(plant, model=model)
    largest = twin.drives["a"].limits.diameter_mm[1]
    for line in (f"diameter {largest:g}", "irate max", "irun", "stop"):
        twin.feed(line.encode() + b"\r", 0.0)
        assert hp.parse_reply(twin.tick(0.0), hp.ULTRA).error is None, line
    assert twin.drives["a"].infuse_ml_min == twin.drives["a"].limits.fastest_ml_min


def test_the_elite_limits_are_one_api_the_twin_and_the_driver_read():
    from muaori_ros.drivers.errors import PumpLimitError
    from muaori_ros.drivers.pump_models import model_limits
    elite = model_limits("elite")
    assert elite.diameter_mm == (0.1, 33.0) and elite.force_percent == (1, 100)
    assert elite.speed_mm_min[1] == pytest.approx(159.00, abs=0.01)      # p. 8
    assert elite.speed_mm_min[0] * 1e3 == pytest.approx(0.15, abs=0.005)   # um/min, p. 8
    assert elite.rate_range_ml_min(14.427)[1] == pytest.approx(25.99, rel=1e-3)
    elite.check_rate(25.9, 14.427)
    with pytest.raises(PumpLimitError, match="outside the elite's range"):
        elite.check_rate(26.1, 14.427)
    with pytest.raises(PumpLimitError, match="0.1 to 33 mm"):
        elite.rate_range_ml_min(40.0)
    assert UltraPumpTwin(make_plant(), model="elite").drives["a"].limits is elite
    assert "estimate" in model_limits("pump33dds").source
    with pytest.raises(PumpLimitError, match="no limits known"):
        model_limits("pump99")
