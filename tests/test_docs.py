"""The documentation builds (Sphinx, MyST, warnings as errors), its generated text agrees with
the code, and every command it and the README show runs as written.

Each page's commands run in order in a folder of their own, as a reader would type them there
(a page's later commands read what its earlier ones wrote), and where a page shows what a
command prints, the output is compared with it. The few commands that need hardware, ROS 2's
own tools or minutes of work are listed in NOT_RUN with the reason; their syntax is still
checked (muaori's parser, the launch files and the node reference for `ros2`, `bash -n`).
No page cites notes outside the repository."""
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from muaori_ros.cli import build_parser, requested_verb
from tests.conftest import ROOT

pytest.importorskip("sphinx")
pytest.importorskip("myst_parser")
pytest.importorskip("sphinxarg")

sys.path.insert(0, str(ROOT / "docs"))
import generate_reference  # noqa: E402  (docs/generate_reference.py)

PAGES = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
# A fenced block and its info string: ```text blocks show what a command prints, ```{name}
# blocks are Sphinx directives, ```python blocks are programs.
BLOCK = re.compile(r"^```([^\n]*)\n(.*?)^```", re.S | re.M)

ROS_TOOLS = "ROS 2's command-line tools (ros2cli, launch) are not on PyPI (tests/test_ros_*.py run the nodes)"
# (page, what the command starts with, why this suite does not run it as written)
NOT_RUN = [
    ("README.md", "python3 -m pip install", "the install: .ci/run runs the README's quick start as written"),
    ("README.md", "muaori run demo", ".ci/run runs the README's quick start as written"),
    ("README.md", "python3 -m pytest", "this suite"),
    ("characterise.md", "muaori characterise '[3//1]' --specimens", "38 s of simulated protocol here; "
     "tests/test_characterise_run.py runs the same protocol on 2 specimens, 1 cycle"),
    ("characterise.md", "muaori characterise '[3//1]' --scene characterise_twins",
     "minutes on the serial twins' wall clock"),
    ("characterise.md", "muaori characterise '[3//1]' --scene hardware", "needs the rig on serial ports"),
    ("characterise.md", "python bench/characterise.py", "a benchmark (about 7.5 min of closed loops a "
     "batch; it writes bench/results)"),
    ("hardware.md", "muaori hw check --pump /dev/ttyUSB0", "needs the pump and sensor on serial ports"),
    ("hardware.md", "muaori hw zero --sensor /dev/ttyACM0", "needs the sensor on a serial port"),
    ("hardware.md", "muaori hw check --sensor /dev/ttyACM0", "needs the sensor on a serial port"),
    ("live.md", "muaori run demo --live", "paced to the wall clock (460 s, 46 s at --speed 10); "
     "tests/test_live.py serves the demo to a client at --speed"),
    ("live.md", "muaori run twins --live", "20 s of wall clock on the twins, serving every interface"),
    ("live.md", "ros2 run", ROS_TOOLS),
    ("numerics.md", "python bench/sim.py", "a benchmark (minutes; it writes bench/results, which "
     "--markdown reads and a clone does not ship)"),
    ("ros.md", "ros2 ", ROS_TOOLS),
    ("ros.md", "python3 -m venv", "sets up a colcon workspace in ~/ros2_ws"),
    ("ros.md", "python3 -m pip install", "sets up a colcon workspace in ~/ros2_ws"),
    ("ros.md", ". ~/ros2_ws/venv/bin/activate", "sets up a colcon workspace in ~/ros2_ws"),
    ("ros.md", "export AMENT_PREFIX_PATH", "sets up a colcon workspace in ~/ros2_ws"),
    ("ros.md", "cd ~/ros2_ws", "sets up a colcon workspace in ~/ros2_ws"),
    ("ros.md", "colcon build", "colcon is not a dependency of this package"),
    ("ros.md", "source install/setup.bash", "a colcon workspace's"),
    ("ros.md", "[sequencer-", "a node's log line in a plain block: output, not a command"),
    ("ros2-install.md", "python3 -m pip install", "the install: .ci/run runs it"),
    ("ros2-install.md", "muaori ros setup", "the ROS tests build muaori_msgs with its code "
     "(tests/ros_support.require_ros)"),
    ("ros2-install.md", "python3 -c \"import rclpy", "the ROS tests import them"),
    ("ros2-install.md", "python3 -m muaori_ros.nodes.planner", "a ROS node that runs until stopped "
     "(tests/test_ros_nodes.py starts each node)"),
    ("ros2-install.md", "source /opt/ros", "needs ROS 2 Jazzy from apt"),
    ("ros2-install.md", "cd ~/ros2_ws", "needs ROS 2 Jazzy from apt"),
    ("ros2-install.md", "rosdep", "needs ROS 2 Jazzy from apt"),
    ("ros2-install.md", "git clone", "needs ROS 2 Jazzy from apt"),
    ("ros2-install.md", "pip install 'rosbags", "needs ROS 2 Jazzy from apt"),
    ("ros2-install.md", "colcon build", "needs ROS 2 Jazzy from apt"),
    ("ros2-install.md", "source install/setup.bash", "needs ROS 2 Jazzy from apt"),
    ("ros2-install.md", "ros2 launch", ROS_TOOLS),
    ("running.md", "muaori run paper_3unit", "three legs and a rowing stroke: 14 s of CPU here, a "
     "third of this file's share of CI; its plan, `muaori plan paper_3unit ... --cycles 3`, runs"),
    ("running.md", "muaori run twins", "20 s of wall clock; tests/test_scene_run.py::test_the_twins_"
     "scene_runs_the_real_drivers_end_to_end runs the scene (its stale-pressure limit widened to 3 s "
     "for a loaded machine)"),
]
NOT_RUN_PROGRAMS = {("ros2-install.md", "# start_graph.py"): "a ROS 2 graph of five processes "
                    "(tests/test_ros_graph.py runs RosGraph); compiled here"}
# Commands that exit 1 as their page says (a warning, a fault); every other one exits 0.
EXIT_1 = [
    ("designs.md", "muaori design --target 30,10,60 --target -20,25,55"),
    ("designs.md", "muaori design --target 30,10,60 --method beam"),
    ("designs.md", "muaori design --target 25,-15,95"),
    ("simulation.md", "muaori sim '[3//1;3//2]' --syringe-ml 20"),
    ("running.md", "muaori run fault_no_snap"),
    ("hardware.md", "muaori hw check --pump /tmp/sensor --sensor /tmp/pump"),
]
# Files of the reader's own that a page's commands read: the test writes copies of shipped ones.
OWN_FILES = {"running.md": {"my_scene.yaml": ROOT / "config" / "scenes" / "sweep.yaml",
                            "my_modules.yaml": ROOT / "config" / "modules.yaml"}}
# ```text blocks: (page, how the block starts) -> the command that prints it, or why it is not
# compared. Numbers of wall time are not compared, nor a progress line's estimate.
SHOWN = {
    ("hardware.md", "pump    /tmp/sensor"): "muaori hw check --pump /tmp/sensor --sensor /tmp/pump",
    ("replay.md", "log run.csv"): "muaori replay run.csv --design paper_3unit --plot pv.png",
    ("running.md", "scene demo (sim)"): "muaori run demo --out runs/a",
    ("running.md", "muaori run demo:"): "muaori run demo --out runs/a",
    ("running.md", "design [2//3;4//6]"): "muaori plan paper_2unit --target 6.86,-12.06,33.98",
}
NOT_COMPARED = {
    ("replay.md", "thresholds seen (kPa), from all 6 logs"): "six logs (30 s); the page runs two",
    ("ros2-install.md", "planner: waiting"): "a ROS 2 graph",
    ("files.md", "muaori_ros/model/"): "the repository's layout, not output",
}


def blocks(page: Path):
    return [(info.strip(), body) for info, body in BLOCK.findall(page.read_text())]


def commands(page: Path) -> list[str]:
    """Every command in the page's shell blocks, in order (`a && b` split, comments dropped)."""
    found = []
    for info, body in blocks(page):
        if info or body.startswith("usage:"):   # a usage text is what --help prints
            continue
        for line in body.replace("\\\n", " ").splitlines():
            line = re.split(r"\s#\s", line, maxsplit=1)[0].strip()
            found += [part.strip() for part in line.split("&&") if part.strip()]
    return found


def looked_up(table, page, command):
    return next((entry[-1] for entry in table if entry[0] == page and command.startswith(entry[1])),
                None)


def all_commands():
    return [(page.name, command) for page in PAGES for command in commands(page)]


def test_the_docs_build_with_warnings_as_errors(tmp_path):
    result = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b",
                             "html", str(ROOT / "docs"), str(tmp_path)], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    nodes = (tmp_path / "nodes.html").read_text()
    assert "/muaori/pump/command" in nodes and "flow_ml_min" in nodes
    assert "muaori replay" in (tmp_path / "cli.html").read_text()       # from the argparse parser


@pytest.fixture(scope="module")
def generated():
    return generate_reference.generated_sections()


def test_the_generated_reference_in_the_pages_is_the_code_s(generated):
    for name, lines in generated.items():
        text = (ROOT / "docs" / name).read_text()
        assert generate_reference.with_generated(text, lines) == text, (
            f"docs/{name} disagrees with the code: run `python docs/generate_reference.py`")


def test_the_generated_text_would_show_a_change_in_the_code(generated):
    text = (ROOT / "docs" / "nodes.md").read_text()
    changed = [line.replace("flow_ml_min", "flow_ml_per_min") for line in generated["nodes.md"]]
    assert generate_reference.with_generated(text, changed) != text


@pytest.mark.parametrize("page, command", all_commands())
def test_every_documented_command_parses_as_written(page, command, generated):
    """muaori commands by the real parser; ros2 ones against the launch files and the node
    reference; every shell block by `bash -n`."""
    words = shlex.split(command)
    if words[0] == "muaori":
        words = [w for w in words[1:] if w != "[--protocol"]
        verb = requested_verb(words)
        assert verb is not None, f"{page}: {command}"
        try:
            build_parser(verb).parse_args(words)
        except SystemExit as exc:
            pytest.fail(f"{page}: {command!r} is refused by the parser ({exc})")
    elif words[0] == "ros2" or words[:2] == ["python3", "-m"] and words[2].startswith("muaori_ros."):
        ros2_syntax(words, declared(generated))
    else:
        result = subprocess.run(["bash", "-n", "-c", command], capture_output=True, text=True)
        assert result.returncode == 0, f"{page}: {command}: {result.stderr}"


def declared(generated) -> dict:
    """Topics (name -> type), actions (name -> type) and node parameters from the reference."""
    text = "\n".join(generated["nodes.md"])
    found = {"topics": {}, "actions": {}, "parameters": {}}
    node = None
    for line in text.splitlines():
        if line.startswith("## "):
            node = line[3:].strip()
            found["parameters"][node] = set()
        cells = [c.strip().strip("`") for c in line.strip("|").split("|")]
        if len(cells) == 3 and node:
            if cells[2] in ("publishes", "subscribes"):
                found["topics"][cells[0]] = cells[1]
            elif cells[2] == "action":
                found["actions"][cells[0]] = cells[1]
            elif cells[1] != "default" and not set(cells[0]) <= {"-"}:
                found["parameters"][node].add(cells[0])
    return found


def ros2_syntax(words, known):
    def parameters_given(rest, node):
        for flag, value in zip(rest, rest[1:]):
            if flag == "-p":   # a node no shipped scene starts (live): its own declarations
                name = value.split(":=")[0]
                own = known["parameters"].get(node) or set(re.findall(
                    r'parameter\(\s*"(\w+)"', (ROOT / "muaori_ros" / "nodes" / f"{node}.py").read_text()))
                assert name in own | {"use_sim_time"}, value
            if flag == "--params-file":
                assert (ROOT / value).is_file(), value
    if words[:2] == ["python3", "-m"]:
        node = words[2].rsplit(".", 1)[1]
        parameters_given(words[3:], node)
    elif words[1] == "launch":
        assert words[2] == "muaori_ros" and (ROOT / "launch" / words[3]).is_file(), words
        launching = (ROOT / "muaori_ros" / "launching.py").read_text()
        from muaori_ros.launching import launch_node_specs, parse_flag
        arguments = dict(word.split(":=") for word in words[4:])
        for name in arguments:
            assert f'DeclareLaunchArgument("{name}"' in launching, name
        default = re.search(r'default_scene="(\w+)"', (ROOT / "launch" / words[3]).read_text())[1]
        launch_node_specs(arguments.get("scene", default), parse_flag(arguments.get("tour", "true"), "tour"),
                          float(arguments.get("time_scale", 0)))
    elif words[1] == "run":
        assert words[2] == "muaori_ros" and (ROOT / "scripts" / words[3]).is_file(), words
        parameters_given(words[4:], words[3])
    elif words[1] == "topic":
        topic = next(w for w in words[3:] if w.startswith("/"))
        assert topic in known["topics"], topic
        if words[2] == "pub":
            assert known["topics"][topic] == words[words.index(topic) + 1]
            assert isinstance(yaml.safe_load(words[words.index(topic) + 2]), dict)
    elif words[1:3] == ["action", "send_goal"]:
        assert known["actions"].get(words[3]) == words[4], words[3:5]
        assert isinstance(yaml.safe_load(words[5]), dict)
    else:
        pytest.fail(f"no syntax check for {shlex.join(words)}")


def test_every_command_not_run_is_listed_with_its_reason_and_every_reason_is_used():
    listed = {(page, start) for page, start, _ in NOT_RUN}
    used = {(page, start) for page, command in all_commands() for p, start, _ in NOT_RUN
            if p == page and command.startswith(start)}
    assert listed == used, f"entries of NOT_RUN no page shows: {listed - used}"
    for page, command in all_commands():
        if looked_up(NOT_RUN, page, command) is None:
            assert command.split()[0] in ("muaori", "mkdir"), f"{page}: {command}: not run, no reason"
    programs = [(page.name, body.splitlines()[0]) for page in PAGES for info, body in blocks(page)
                if info == "python"]
    assert len(programs) == len(NOT_RUN_PROGRAMS) and all(
        any(p == page and first.startswith(start) for p, start in NOT_RUN_PROGRAMS) for page, first in programs)
    shown = {(page.name, body.splitlines()[0]) for page in PAGES for info, body in blocks(page)
             if info == "text"}
    keys = {(p, start) for p, start in list(SHOWN) + list(NOT_COMPARED)}
    matched = {(p, start) for p, start in keys for page, first in shown
               if p == page and first.startswith(start)}
    assert matched == keys and len(shown) == len(keys), (shown, keys)


def test_the_programs_the_docs_show_compile():
    for page in PAGES:
        for info, body in blocks(page):
            if info == "python":
                compile(body, f"{page.name}: {body.splitlines()[0]}", "exec")


def comparable(line: str) -> str:
    """A printed line without what the wall clock decides, its runs of spaces as one (a
    table's columns are as wide as its paths)."""
    line = re.sub(r"in \d+(\.\d+)? s, stopped", "in # s, stopped", " ".join(line.split()))
    return re.sub(r"; \d+ s wall.*", "; # s wall", line)


def shown_outputs(page: Path) -> dict[str, list[str]]:
    """command -> the lines the page shows it printing (the lines it elides as ... left out,
    and a progress line's estimate, which depends on when the 5 s line fell)."""
    found = {}
    for info, body in blocks(page):
        lines = body.splitlines()
        command = next((c for (p, start), c in SHOWN.items()
                        if p == page.name and lines and lines[0].startswith(start)), None)
        if info == "text" and command:
            found[command] = [comparable(line) for line in lines
                              if line.strip() not in ("", "...") and "wall left" not in line]
    return found


# serve-sim, bound to this process: if pytest dies without its finally, the kernel sends the
# server SIGINT, its Ctrl-C (muaori_ros.runtime.lifeline).
SERVE = ("import signal, sys; from muaori_ros.runtime.lifeline import bind_to_parent; "
         "bind_to_parent(signal.SIGINT); from muaori_ros.cli import main; sys.exit(main(sys.argv[1:]))")


class SimulatedDevices:
    """serve-sim as the page starts it: in the background until the next one or the page's end."""

    def __init__(self):
        self.process = None

    def start(self, words, folder: Path):
        from muaori_ros.runtime.lifeline import child_environment
        self.stop()
        self.process = subprocess.Popen([sys.executable, "-c", SERVE] + words, cwd=folder,
                                        env=child_environment(), stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True)
        links = [Path(words[words.index(flag) + 1]) for flag in ("--pump-link", "--sensor-link")]
        deadline = time.monotonic() + 120
        while not all(link.exists() for link in links):
            assert self.process.poll() is None, self.process.stdout.read()
            assert time.monotonic() < deadline, "serve-sim made no links in 120 s"
            time.sleep(0.05)

    def stop(self):
        if self.process is not None:
            self.process.send_signal(signal.SIGINT)
            try:
                assert self.process.wait(timeout=30) == 0, self.process.stdout.read()
            finally:
                self.process.kill()
                self.process.wait()
                self.process = None


PAGES_WITH_RUNS = sorted({page for page, command in all_commands()
                          if looked_up(NOT_RUN, page, command) is None})


@pytest.mark.parametrize("page", PAGES_WITH_RUNS)
def test_the_page_s_commands_run_as_written(page, tmp_path, monkeypatch, capsys):
    """In the order the page gives them, in a folder of their own; the output a page shows is
    what the command prints. `/tmp/` in a page is this folder (two suites on one machine must
    not serve the same link)."""
    from muaori_ros.cli import main
    monkeypatch.chdir(tmp_path)
    path = ROOT / page if page == "README.md" else ROOT / "docs" / page
    expected = shown_outputs(path)
    devices = SimulatedDevices()
    try:
        for command in commands(path):
            if looked_up(NOT_RUN, page, command) is not None:
                continue
            words = [w.replace("/tmp/", f"{tmp_path}/") for w in shlex.split(command)]
            for word in words:
                if word in OWN_FILES.get(page, {}) and not (tmp_path / word).exists():
                    (tmp_path / word).write_text(OWN_FILES[page][word].read_text())
            if words[0] == "mkdir":
                subprocess.run(words, check=True)
                continue
            if words[1] == "serve-sim":
                devices.start(words[1:], tmp_path)
                continue
            status = main(words[1:])
            out, err = capsys.readouterr()
            wanted = 1 if looked_up([(p, s, 1) for p, s in EXIT_1], page, command) else 0
            assert status == wanted, f"{page}: {command}: exit {status}\n{out[-2000:]}\n{err[-2000:]}"
            if command in expected:
                printed = [comparable(line) for line in
                           (out + err).replace(f"{tmp_path}/", "/tmp/").splitlines()]
                missing = [line for line in expected[command] if line not in printed]
                assert not missing, f"{page}: {command} printed\n{out}{err}\nnot: {missing}"
    finally:
        devices.stop()
    assert set(expected) <= set(commands(path)), "a shown output's command is not on the page"


def test_the_docs_cite_nothing_outside_the_repository():
    cited = [p for p in (ROOT / "muaori_ros").rglob("*.py")] + list((ROOT / "config").rglob("*.yaml"))
    cited += PAGES + list((ROOT / "sim_driver").rglob("*.py")) + list((ROOT / "bench").rglob("*.py"))
    offending = [str(p) for p in cited if re.search(r"\.\./shared|(?<!docs/)\b(MODEL|NUMERICS)\.md",
                                                   p.read_text())]
    assert offending == []


def test_the_readme_is_a_first_screen():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) < 70
    assert "## Quick start" in text and "## Where to go next" in text and "![" in text
    for link in re.findall(r"\]\((docs/[^)]+)\)", text):
        assert (ROOT / link).is_file(), link
