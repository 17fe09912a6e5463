"""A `muaori run` killed with SIGKILL leaves a bag that rosbags' AnyReader opens as it stands
(metadata.yaml written at the start and kept current, the mcap file ending in an open tail
after every flush), `muaori bag repair` closes, and `muaori plot` says was cut short."""
import json
import os
import signal
import subprocess
import sys
import time

import yaml



def _recorded(bag):
    try:
        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        return info["message_count"]
    except (OSError, TypeError, KeyError, yaml.YAMLError):
        return 0


def _main(capsys, *argv):
    from muaori_ros.cli import main
    status = main([str(a) for a in argv])
    return status, capsys.readouterr().out


def test_a_run_killed_hard_leaves_a_bag_anyreader_opens_and_a_plot_that_says_so(tmp_path, capsys):
    from rosbags.highlevel import AnyReader

    from muaori_ros.commands.plot import read_run
    from muaori_ros.plots import overlapping_texts
    from muaori_ros.plots.run import run_figure
    out = tmp_path / "run"
    process = subprocess.Popen([sys.executable, "-m", "muaori_ros.cli", "run", "paper_3unit",
                                "--out", str(out)], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while _recorded(out / "bag") < 1000 and process.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.05)           # until metadata.yaml says thousands of messages are in
        assert process.poll() is None, "the run ended before it could be killed"
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    bag = out / "bag"
    counted = _recorded(bag)
    with AnyReader([bag]) as reader:
        read = sum(1 for _ in reader.messages())
        assert "/muaori/pressure" in reader.topics
    assert read >= counted >= 1000
    status, out_text = _main(capsys, "plot", out, "--json")
    summary = json.loads(out_text)
    assert status == 0 and summary["cut_short"] is True and summary["end_s"] > 0
    status, out_text = _main(capsys, "plot", out, "--out", tmp_path / "again.png")
    assert "the run was cut short" in out_text
    figure = run_figure(read_run(out))      # the cut-short words fit the figure at print size
    legend = [t.get_text() for t in figure.axes[-1].get_legend().get_texts()]
    assert any("cut short before this goal ended" in t for t in legend)
    assert overlapping_texts(figure) == []
    status, out_text = _main(capsys, "bag", "repair", bag, "--json")
    repaired = json.loads(out_text)
    assert repaired["repaired"] and repaired["messages"] >= read
    status, out_text = _main(capsys, "plot", out, "--json", "--out", tmp_path / "closed.png")
    assert json.loads(out_text)["cut_short"] is False
