"""Node executables: one launcher per node kind for `ros2 run`, nothing generic on pip's PATH."""
import ast
import os
import runpy
import stat
import tomllib

import pytest

from muaori_ros.nodes.registry import NODE_KINDS
from tests.conftest import ROOT

SCRIPTS = ROOT / "scripts"


def node_module(kind):
    return kind.shell.split(":")[0]


def test_project_scripts_hold_only_the_muaori_cli():
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"muaori": "muaori_ros.cli:main"}


def test_the_launchers_are_exactly_the_node_kinds():
    assert sorted(p.name for p in SCRIPTS.iterdir() if p.is_file()) == sorted(NODE_KINDS)


@pytest.mark.parametrize("name", sorted(NODE_KINDS))
def test_every_launcher_is_an_executable_python_script(name):
    path = SCRIPTS / name
    assert path.read_text().startswith("#!/usr/bin/env python3\n")
    assert path.stat().st_mode & stat.S_IXUSR and os.access(path, os.X_OK)


@pytest.mark.parametrize("name", sorted(NODE_KINDS))
def test_every_launcher_imports_its_nodes_main(name):
    tree = ast.parse((SCRIPTS / name).read_text())
    imports = [(node.module, [alias.name for alias in node.names])
               for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)]
    assert imports == [(node_module(NODE_KINDS[name]), ["main"])]
    namespace = runpy.run_path(str(SCRIPTS / name), run_name="not_main")   # imports, runs nothing
    module = __import__(node_module(NODE_KINDS[name]), fromlist=["main"])
    assert namespace["main"] is module.main


@pytest.mark.parametrize("name", sorted(NODE_KINDS))
def test_every_launcher_exits_with_its_nodes_status(name, monkeypatch):
    module = __import__(node_module(NODE_KINDS[name]), fromlist=["main"])
    # rclpy is not installed here, so the node's own main cannot run; its status is stood in
    # for to check the launcher's wiring (status in, the same exit status out).
    monkeypatch.setattr(module, "main", lambda: 2)
    with pytest.raises(SystemExit) as stopped:
        runpy.run_path(str(SCRIPTS / name), run_name="__main__")
    assert stopped.value.code == 2


@pytest.mark.parametrize("name", sorted(NODE_KINDS))
def test_every_node_main_returns_run_nodes_exit_status(name):
    module = __import__(node_module(NODE_KINDS[name]), fromlist=["main"])
    tree = ast.parse(open(module.__file__).read())
    main = next(node for node in tree.body if isinstance(node, ast.FunctionDef) and node.name == "main")
    assert ast.unparse(main.returns) == "int"
    last = main.body[-1]
    assert isinstance(last, ast.Return) and isinstance(last.value, ast.Call)
    assert ast.unparse(last.value.func) == "run_node"


def test_setup_installs_every_launcher_to_lib_muaori_ros(monkeypatch):
    import setuptools
    captured = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kwargs: captured.update(kwargs))
    runpy.run_path(str(ROOT / "setup.py"), run_name="__main__")   # the data files colcon installs
    data_files = dict(captured["data_files"])
    assert data_files["lib/muaori_ros"] == [f"scripts/{name}" for name in sorted(NODE_KINDS)]


def test_launch_tour_false_starts_a_planner_that_waits_for_targets():
    from muaori_ros.launching import launch_node_specs
    with_tour = {name: p for name, _, p in launch_node_specs("demo")}
    bench = {name: p for name, _, p in launch_node_specs("demo", tour=False)}
    assert with_tour["planner"]["targets_mm"] and with_tour["planner"]["target_states"]
    assert bench["planner"]["targets_mm"] == bench["planner"]["target_states"] == ""
    assert {k: v for k, v in bench["planner"].items() if k not in ("targets_mm", "target_states")} == \
        {k: v for k, v in with_tour["planner"].items() if k not in ("targets_mm", "target_states")}
    assert {n: p for n, p in bench.items() if n != "planner"} == {n: p for n, p in with_tour.items() if n != "planner"}


def test_launch_time_scale_makes_the_sim_the_clock_and_only_on_a_sim_scene():
    from muaori_ros.errors import SceneError
    from muaori_ros.launching import launch_node_specs, parse_flag
    specs = {name: p for name, _, p in launch_node_specs("demo", time_scale=10.0)}
    assert specs["sim"]["publish_clock"] is True and specs["sim"]["time_scale"] == 10.0
    assert all(p["use_sim_time"] is True for name, p in specs.items() if name != "sim")
    with pytest.raises(SceneError, match="wall clock"):
        launch_node_specs("hardware", time_scale=10.0)
    assert parse_flag("False", "tour") is False and parse_flag("true", "tour") is True
    with pytest.raises(SceneError, match="true or false"):
        parse_flag("maybe", "tour")


def test_every_launched_node_gets_the_shared_parameters():
    from muaori_ros.launching import launch_node_specs
    for name, _, parameters in launch_node_specs("demo"):
        assert parameters["tube_resistance_kpa_per_ml_min"] == pytest.approx(0.106917), name
        assert parameters["busy_policy"] == "preempt"


def test_a_launched_nodes_own_parameters_are_addressed_to_it_so_a_typo_is_refused(tmp_path):
    """launch_ros would put a dict of parameters under `/**`, where a misspelt name passes
    unseen; the launch files hand each node a file with its own names under its name."""
    import yaml
    from muaori_ros.launching import launch_parameter_files
    scene = tmp_path / "typo.yaml"
    scene.write_text((ROOT / "config/scenes/demo.yaml").read_text().replace(
        "      mode: quasi-static", "      mode: quasi-static\n      noise_kpaa: 0.2"))
    files = {name: path for name, _, path in launch_parameter_files(str(scene), tmp_path)}
    sim = yaml.safe_load(files["sim"].read_text())
    assert sim["sim"]["ros__parameters"]["noise_kpaa"] == 0.2
    assert "noise_kpaa" not in sim["/**"]["ros__parameters"]
    assert sim["/**"]["ros__parameters"]["tube_resistance_kpa_per_ml_min"] == pytest.approx(0.106917)
    planner = yaml.safe_load(files["planner"].read_text())
    assert planner["planner"]["ros__parameters"]["target_states"] == "01"


def test_a_graph_does_not_write_over_the_logs_of_an_earlier_one(tmp_path):
    from muaori_ros.errors import SceneError
    from muaori_ros.ros_graph import RosGraph
    (tmp_path / "sim.log").write_text("an earlier run's log\n")
    with pytest.raises(SceneError, match="holds the logs of an earlier graph \\(sim.log\\)"):
        RosGraph("paper_2unit", tmp_path).plan()
    assert (tmp_path / "sim.log").read_text() == "an earlier run's log\n"
    assert {n.name for n in RosGraph("paper_2unit", tmp_path, overwrite=True).plan()} >= {"sim", "planner"}
