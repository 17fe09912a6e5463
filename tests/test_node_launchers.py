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
