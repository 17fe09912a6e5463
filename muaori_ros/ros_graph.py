"""A scene's nodes as a real ROS 2 graph: every node its own process, over DDS.

What `ros2 launch muaori_ros sim.launch.py` does on a ROS machine, for environments that have
rclpy (the PyPI wheels) but no `launch`: each node of the scene is started as
`python -m muaori_ros.nodes.<kind> --ros-args -r __node:=<name> --params-file <file>`, with
the scene's parameters written as a ROS parameter file. With `time_scale` the sim node owns
the time (`publish_clock`) and every other node follows it (`use_sim_time`).

Stopping sends one signal to each node (SIGINT by default, as Ctrl-C or `ros2 launch` do),
waits for them to exit and kills what is left after the timeout. Exit codes and each node's
log file are kept for whoever started the graph. Whatever ends the process that started the
graph -- SIGKILL included, where no `finally` runs -- its nodes get SIGTERM from the kernel
and stop (muaori_ros.runtime.lifeline).
"""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .errors import SceneError
from .runtime.lifeline import child_environment
from .runtime.params import dump_parameters
from .scene import load_scene, node_parameter_document, scene_nodes


@dataclass
class NodeProcess:
    name: str
    kind: str
    command: list[str]
    log_path: Path
    process: subprocess.Popen | None = None
    exit_code: int | None = None
    log_start: int = 0       # where this run's part of the log file begins (a restart appends)

    def log(self) -> str:
        """What this run of the node has logged (a restarted node's earlier runs stay in the file)."""
        if not self.log_path.exists():
            return ""
        with self.log_path.open("rb") as log:
            log.seek(self.log_start)
            return log.read().decode(errors="replace")


def node_command(kind: str, name: str, params_file: Path | None = None,
                 parameters: dict[str, Any] | None = None) -> list[str]:
    """The command line of one node process (`-p` for each of `parameters`)."""
    command = [sys.executable, "-m", f"muaori_ros.nodes.{kind}", "--ros-args", "-r", f"__node:={name}"]
    if params_file is not None:
        command += ["--params-file", str(params_file)]
    for key, value in (parameters or {}).items():
        command += ["-p", f"{key}:={yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()}"]
    return command


@dataclass
class RosGraph:
    """The processes of one scene's graph. Use as a context manager (stops on exit)."""

    scene: str
    folder: Path
    time_scale: float | None = None
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    only: tuple[str, ...] | None = None          # start just these nodes of the scene
    # nodes beside the scene's, started as they are: (name, kind, parameters), e.g. `live`
    extra_nodes: tuple[tuple[str, str, dict[str, Any]], ...] = ()
    env: dict[str, str] | None = None
    cwd: Path | None = None            # where the node processes start (None: here)
    overwrite: bool = False            # replace the logs of an earlier graph in `folder`
    nodes: list[NodeProcess] = field(default_factory=list)

    def plan(self) -> list[NodeProcess]:
        """Write each node's parameter file and return the processes to start."""
        scene = load_scene(self.scene)
        if scene.hardware == "twins":
            raise SceneError(f"scene {scene.name}: the serial twins exist only under `muaori run`")
        chosen = [n for n in scene_nodes(scene) if self.only is None or n[0] in self.only]
        if not self.nodes and not self.overwrite:
            self._refuse_earlier_logs([name for name, _, _ in chosen + list(self.extra_nodes)])
        self.folder.mkdir(parents=True, exist_ok=True)
        planned = []
        for name, kind, parameters in chosen + list(self.extra_nodes):
            parameters = {**parameters, **self.overrides.get(name, {})}
            if self.time_scale is not None:
                if kind == "sim":
                    parameters.update(publish_clock=True, time_scale=float(self.time_scale))
                else:
                    parameters["use_sim_time"] = True
            params_file = self.folder / f"{name}.params.yaml"
            params_file.write_text(dump_parameters(node_parameter_document(scene, name, parameters)))
            planned.append(NodeProcess(name, kind, node_command(kind, name, params_file),
                                       self.folder / f"{name}.log"))
        return planned

    def _refuse_earlier_logs(self, names: list[str]) -> None:
        """A folder holding an earlier graph's node logs is not written over unless asked."""
        earlier = [f"{name}.log" for name in names if (self.folder / f"{name}.log").exists()]
        if earlier:
            raise SceneError(f"{self.folder} holds the logs of an earlier graph ({', '.join(earlier)}): "
                             "give the graph another folder, or overwrite=True to replace them")

    def start(self) -> "RosGraph":
        self.nodes = self.plan()
        for node in self.nodes:
            self._launch(node)
        return self

    def _launch(self, node: NodeProcess, mode: str = "w") -> None:
        # each node ends with this process, whatever ends it (runtime.lifeline)
        env = child_environment(self.env)
        env.setdefault("PYTHONUNBUFFERED", "1")
        # rclpy prints its log lines to stderr; line-buffered so a killed node keeps them
        env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "0")
        with node.log_path.open(mode) as log:
            if mode == "a":
                log.write(f"--- {node.name} restarted: {' '.join(node.command[1:])}\n")
                log.flush()
            node.log_start = log.tell()
            # own process group: a signal reaches a node only when it is sent to it
            node.process = subprocess.Popen(node.command, stdout=log, stderr=subprocess.STDOUT,
                                            env=env, cwd=self.cwd, start_new_session=True)

    def restart(self, names: tuple[str, ...], overrides: dict[str, dict[str, Any]],
                timeout_s: float = 20.0) -> dict[str, int]:
        """Stop these nodes (SIGINT), then start them again with `overrides` on top of their
        parameters; the rest of the graph runs on. Returns the stopped nodes' exit codes."""
        stopping = [self.node(name) for name in names]
        codes = self._stop(stopping, signal.SIGINT, timeout_s)
        for name, extra in overrides.items():
            self.overrides[name] = {**self.overrides.get(name, {}), **extra}
        fresh = {n.name: n for n in self.plan() if n.name in names}
        for index, node in enumerate(self.nodes):
            if node.name in fresh:
                self.nodes[index] = fresh[node.name]
                self._launch(fresh[node.name], mode="a")     # the first run's log is kept
        return codes

    def node(self, name: str) -> NodeProcess:
        for node in self.nodes:
            if node.name == name:
                return node
        raise KeyError(name)

    def running(self) -> list[str]:
        return [n.name for n in self.nodes if n.process is not None and n.process.poll() is None]

    def stop(self, signum: int = signal.SIGINT, timeout_s: float = 20.0) -> dict[str, int]:
        """One signal to every running node, then wait; what is still running is killed."""
        return self._stop(self.nodes, signum, timeout_s)

    @staticmethod
    def _stop(nodes: list[NodeProcess], signum: int, timeout_s: float) -> dict[str, int]:
        for node in nodes:
            if node.process is not None and node.process.poll() is None:
                node.process.send_signal(signum)
        deadline = time.monotonic() + timeout_s
        for node in nodes:
            if node.process is None:
                continue
            try:
                node.exit_code = node.process.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                node.process.kill()
                node.exit_code = node.process.wait()
        return {node.name: node.exit_code for node in nodes}

    def __enter__(self) -> "RosGraph":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
