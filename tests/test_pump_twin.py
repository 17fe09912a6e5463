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
                         "metrics", "crate"])
TEXT = st.text(alphabet=st.characters(blacklist_characters="\r\n"), max_size=8)


@pytest.fixture(scope="module")
def plant():
    return make_plant()


@settings(max_examples=200, deadline=None)
@given(words=st.lists(st.one_of(WORDS, TEXT), max_size=6),
       kind=st.sampled_from(["twin", "independent", "model33"]))
def test_twins_answer_any_command_line_with_one_well_formed_reply(plant, words, kind):
    if kind == "model33":
        twin, dialect = Model33Twin(plant), hp.MODEL33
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
