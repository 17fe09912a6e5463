"""Harvard pump protocol at byte level: commands, every documented reply and error form, values."""
import pytest
from hypothesis import given, settings, strategies as st

from muaori_ros.drivers import harvard_protocol as hp
from muaori_ros.drivers.errors import ProtocolParseError

P = hp.Prompt


@pytest.mark.parametrize("command, address, style, expected", [
    ("irate 10 ml/min", 0, "auto", b"irate 10 ml/min\r"),
    ("irate 10 ml/min", 12, "auto", b"12irate 10 ml/min\r"),
    ("irat a 10 ml/min", 12, "colon", b"12:irat a 10 ml/min\r"),
    ("ver", 3, "digits", b"3ver\r"),
    ("ver", 3, "none", b"ver\r"),
    ("", 0, "auto", b"\r"),
])
def test_commands_are_framed_with_address_prefix_and_cr(command, address, style, expected):
    assert hp.encode_command(command, address, style) == expected


@pytest.mark.parametrize("command, address, style", [
    ("irun\r", 0, "auto"), ("irun", 100, "auto"), ("irun", -1, "auto"), ("irun", 0, "dash"),
    ("\u00e9", 0, "auto"),
])
def test_bad_commands_are_refused(command, address, style):
    with pytest.raises(ProtocolParseError):
        hp.encode_command(command, address, style)


@pytest.mark.parametrize("raw, prompt", [
    (b"\n:", P.IDLE), (b"\n>", P.INFUSING), (b"\n<", P.WITHDRAWING),
    (b"\n*", P.STALLED), (b"\nT*", P.TARGET_REACHED),
])
def test_every_ultra_prompt_is_read(raw, prompt):
    reply = hp.parse_reply(raw)
    assert reply.prompt is prompt and reply.lines == () and reply.error is None


def test_ultra_reply_lines_are_read_with_and_without_address():
    assert hp.parse_reply(b"\n10 ml/min\r\n:").lines == ("10 ml/min",)
    reply = hp.parse_reply(b"\n07:10 ml/min\r\n07>", address=7)
    assert reply.lines == ("10 ml/min",) and reply.prompt is P.INFUSING and reply.address == 7


def test_reply_from_another_address_is_a_parse_error():
    with pytest.raises(ProtocolParseError, match="address 8, expected 7"):
        hp.parse_reply(b"\n08:", address=7)


@pytest.mark.parametrize("raw, kind, argument, reason", [
    (b"\nCommand error:\r\n   Unknown command\r\n:", "command", "", "Unknown command"),
    (b"\nArgument error: 10x\r\n   Invalid number\r\n:", "argument", "10x", "Invalid number"),
    (b"\nRange error: 900\r\n   Out of range\r\n>", "range", "900", "Out of range"),
])
def test_ultra_error_forms_give_kind_argument_and_reason(raw, kind, argument, reason):
    error = hp.parse_reply(raw).error
    assert (error.kind, error.argument, error.reason) == (kind, argument, reason)


def test_leaked_target_prompt_is_stripped_from_the_first_line():
    reply = hp.parse_reply(b"\nT*10 ml/min\r\n:")
    assert reply.lines == ("10 ml/min",) and P.TARGET_REACHED in reply.leaked_prompts
    reply = hp.parse_reply(b"\nT*\n1.5 ml\r\n:")
    assert reply.lines == ("1.5 ml",) and reply.leaked_prompts == (P.TARGET_REACHED,)


def test_echoed_command_is_kept_apart_from_the_reply():
    reply = hp.parse_reply(b"ivolume\r\n1.5 ml\r\n:")
    assert reply.preamble == "ivolume" and reply.lines == ("1.5 ml",)


def test_xon_after_prompt_is_ignored_and_makes_the_end_definite():
    assert hp.parse_reply(b"\n:\x11").prompt is P.IDLE
    assert hp.reply_end(b"\n:\x11") == (True, True)
    assert hp.reply_end(b"\n:") == (True, False)


@pytest.mark.parametrize("partial", [b"", b"\n", b"\n10 ml/m", b"\n10 ml/min\r", b"\n00", b"\nT"])
def test_incomplete_replies_are_not_taken_for_whole(partial):
    assert hp.reply_end(partial) == (False, False)


def test_min_lines_waits_for_text_past_a_leaked_prompt():
    assert hp.reply_end(b"\nT*", min_lines=1) == (False, False)
    assert hp.reply_end(b"\nT*\n10 ml/min\r\n:", min_lines=1)[0]


@pytest.mark.parametrize("raw, kind, prompt", [
    (b"\r\n?\r\n:", "syntax", P.IDLE), (b"\r\nNA\r\n>", "not_now", P.INFUSING),
    (b"\r\nOOR\r\n:", "out_of_range", P.IDLE), (b"\r\n?", "syntax", None),
    (b"\r\n05OOR", "out_of_range", None),
])
def test_model33_error_forms(raw, kind, prompt):
    reply = hp.parse_reply(raw, hp.MODEL33)
    assert reply.error.kind == kind and reply.prompt is prompt


def test_model33_reply_and_prompts():
    assert hp.parse_reply(b"\r\n33V2.0\r\n:", hp.MODEL33).lines == ("33V2.0",)
    assert hp.parse_reply(b"\r\n02*", hp.MODEL33, address=2).prompt is P.STALLED
    with pytest.raises(ProtocolParseError):  # T* is not a Model 33 prompt
        hp.parse_reply(b"\r\nT*", hp.MODEL33)


@pytest.mark.parametrize("raw", [b"", b"10 ml/min", b"\n10 ml/min\r", b"\n\xff:", b"\nabc"])
def test_malformed_replies_are_parse_errors(raw):
    with pytest.raises(ProtocolParseError):
        hp.parse_reply(raw)


@pytest.mark.parametrize("text, ml_min", [
    ("10 ml/min", 10.0), ("5 u/m", 0.005), ("600 ul/hr", 0.01), ("2.5 nl/min", 2.5e-6),
    ("1 ml/h", 1 / 60), ("3 ml/s", 180.0), ("12 UM", 0.012), ("60 MH", 1.0),
])
def test_rates_convert_to_ml_per_minute(text, ml_min):
    assert hp.rate_to_ml_min(hp.parse_quantity(text)) == pytest.approx(ml_min)


def test_rate_limits_and_axis_lines():
    assert hp.parse_rate_limits("1.5 nl/min to 52.2 ml/min") == pytest.approx((1.5e-6, 52.2))
    assert hp.parse_axis_lines(["A: 10 ml/min", "B: 2 ml/min"]) == {"a": "10 ml/min", "b": "2 ml/min"}
    with pytest.raises(ProtocolParseError):
        hp.parse_rate_limits("52.2 ml/min to 1 ml/min")
    with pytest.raises(ProtocolParseError):
        hp.parse_axis_lines(["10 ml/min"])


def test_status_flags_are_read():
    text = hp.encode_status(10.0, 1.234, 2.5, "withdraw", True, True, True)
    assert text.split()[1:] == ["1234", "2500000000000", "W.S.WT"]  # Legato: ms, six flags
    status = hp.parse_status(text)
    assert status.rate_ml_min == pytest.approx(10.0) and status.volume_ml == pytest.approx(2.5)
    assert (status.direction, status.running, status.stalled, status.target_reached) == \
        ("withdraw", True, True, True)
    assert status.direction_port == "withdraw" and status.time_s == pytest.approx(1.234)
    idle = hp.parse_status("0 0 0 i...I.")
    assert idle.running is False and idle.direction == "infuse" and not idle.stalled
    assert idle.target_reached is False


def test_five_flag_phd_ultra_status_is_read_without_claiming_run_or_target():
    # PHD ULTRA manual: five flags (direction, limit switch, stall, trigger, direction port),
    # time in seconds, no target flag: a trigger `T` in the fourth place is not a target
    text = hp.encode_status(1.0, 12.0, 0.5, "infuse", True, False, True, n_flags=5)
    assert text.split()[1:] == ["12", "500000000000", "i...I"]
    status = hp.parse_status("16666666667 12 500000000000 i..TI")
    assert status.trigger_high and status.target_reached is None and status.running is None
    assert status.direction == status.direction_port == "infuse" and status.time_s == 12.0
    assert hp.parse_status("0 3 0 w.S.W").stalled
    for bad in ("0 0 0 i.S.", "0 0 0 i.S.I.T", "0 0 0 x...I", "0 0 0 i.X.I"):
        with pytest.raises(ProtocolParseError):
            hp.parse_status(bad)


def test_range_limits_are_shown_inward_so_a_shown_limit_stays_in_range():
    assert hp.format_number(26.6655, 5, "down") == "26.665"
    assert hp.format_number(26.6655, 5, "up") == "26.666"
    assert hp.format_number(26.665, 5, "down") == hp.format_number(26.665, 5, "up") == "26.665"
    assert hp.format_rate(0.016673456, rounding="up") == ("16.674", "ul/min")
    assert hp.format_rate(0.016673456, rounding="down") == ("16.673", "ul/min")


@pytest.mark.parametrize("text, model, withdraws, firmware", [
    ("11 ELITE I/W Single 3.0.4", "elite", True, "3.0.4"),
    ("11 PICO PLUS ELITE 3.0.7", "elite", None, "3.0.7"),
    ("PHD ULTRA I/W 3.0.4", "phd_ultra", True, "3.0.4"),
    ("33 DDS I/W Dual 1.0.5", "pump33dds", True, "1.0.5"),
    ("Pump 11 Elite 3.0.6 (simulated)", "elite", None, "3.0.6"),
])
def test_version_forms_tell_model_direction_and_firmware(text, model, withdraws, firmware):
    identity = hp.parse_identity([text])
    assert (identity.model, identity.withdraws, identity.firmware) == (model, withdraws, firmware)


@pytest.mark.parametrize("lines, protocol, model", [
    (["33V2.0"], "ultra", "model33"), (["Pump 33 DDS 1.0.5"], "ultra", "pump33dds"),
    (["ELITE 11 3.0.6"], "ultra", "elite"), (["PHD ULTRA 3.0"], "ultra", "phd_ultra"),
    (["something else"], "ultra", "unknown"),
])
def test_identity_from_version_answer(lines, protocol, model):
    identity = hp.parse_identity(lines)
    assert identity.model == model and (identity.protocol == "model33") == (model == "model33")


# ------------------------------------------------------------------ fuzzing

REPLY_ALPHABET = st.sampled_from(list(b"\r\n:<>*T0123456789 AaBbmlu/rc?NOR\x11\x13\xff\x00"))


@settings(max_examples=400, deadline=None)
@given(st.one_of(st.binary(max_size=80), st.lists(REPLY_ALPHABET, max_size=60).map(bytes)),
       st.sampled_from([hp.ULTRA, hp.MODEL33]), st.sampled_from([None, 0, 7]))
def test_reply_parser_returns_a_reply_or_a_parse_error_for_any_bytes(raw, dialect, address):
    candidate, definite = hp.reply_end(raw, dialect)
    assert isinstance(candidate, bool) and isinstance(definite, bool)
    try:
        reply = hp.parse_reply(raw, dialect, address)
    except ProtocolParseError:
        return
    assert reply.prompt is not None or reply.error is not None


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=40))
def test_value_parsers_raise_only_parse_errors(text):
    for parser in (hp.parse_quantity, hp.parse_rate_limits, hp.parse_status,
                   lambda t: hp.parse_axis_lines([t]), lambda t: hp.parse_identity([t]),
                   lambda t: hp.rate_to_ml_min(hp.parse_quantity(t)),
                   lambda t: hp.volume_to_ml(hp.parse_quantity(t))):
        try:
            parser(text)
        except ProtocolParseError:
            pass


@settings(max_examples=200, deadline=None)
@given(st.lists(st.text(alphabet=st.characters(min_codepoint=0x20, max_codepoint=0x7E),
                        max_size=20).filter(lambda s: s.strip() and not hp.ULTRA.prompt_pattern.fullmatch(s.strip())
                                            and not s.startswith("T*")
                                            and not s[2:3] == ":"), max_size=4),
       st.sampled_from(list(P)))
def test_framed_lines_round_trip(lines, prompt):
    raw = "".join(f"\n{line}\r" for line in lines).encode() + f"\n{prompt.value}".encode()
    reply = hp.parse_reply(raw)
    assert reply.prompt is prompt
    if reply.error is None:
        assert list(reply.lines) == [line.strip("\r") for line in lines]
