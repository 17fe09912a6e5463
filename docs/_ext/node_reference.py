"""Sphinx extension: the reference of every ROS node, and the table of shipped scenes,
generated from the code and the scene files.

The directive `muaori-nodes` builds each node kind the way `muaori run` does (in a local
graph, with the parameters of a shipped scene that starts it) on a runtime that records what
the node declares: its parameters (name, default, description), the topics it publishes and
subscribes, its services and actions. So the reference is what the nodes declare, never a
second copy of it.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

from docutils import nodes
from docutils.parsers.rst import Directive
from docutils.statemachine import StringList


def _recording_graph():
    from muaori_ros.runtime.local import LocalGraph, LocalRuntime
    from muaori_ros.runtime.params import node_parameters

    class RecordingRuntime(LocalRuntime):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.record = {"parameters": [], "publishes": [], "subscribes": [],
                           "services": [], "actions": []}

        def parameter(self, name, default, description):
            value = super().parameter(name, default, description)
            self.record["parameters"].append((name, default, description))
            return value

        def publisher(self, topic):
            self.record["publishes"].append(topic)
            return super().publisher(topic)

        def subscription(self, topic, callback):
            self.record["subscribes"].append(topic)
            return super().subscription(topic, callback)

        def raw_subscription(self, topic, callback):
            self.record["subscribes"].append(topic)
            return super().raw_subscription(topic, callback)

        def service(self, spec, *args, **kwargs):
            self.record["services"].append(spec)
            return super().service(spec, *args, **kwargs)

        def action_server(self, spec, *args, **kwargs):
            self.record["actions"].append(spec)
            return super().action_server(spec, *args, **kwargs)

    class RecordingGraph(LocalGraph):
        def add_node(self, shell, name, namespace=""):
            runtime = RecordingRuntime(self, name, node_parameters(self.parameters, name, namespace))
            instance = shell(runtime)
            self.nodes[name] = (instance, runtime)
            return instance

    return RecordingGraph


def declared_by_kind() -> dict[str, dict]:
    """For each node kind a shipped scene starts (and replay, on a small log): what it declares."""
    from functools import partial

    from muaori_ros.nodes.registry import NODE_KINDS
    from muaori_ros.runner import make_twins
    from muaori_ros.scene import load_scene, shipped_scenes

    graph_class = _recording_graph()
    found: dict[str, dict] = {}
    scenes = [load_scene(name) for name in shipped_scenes()]
    for scene in scenes:
        wanted = [n for n in scene.nodes if n.kind.name not in found]
        if not wanted or scene.hardware == "serial":
            continue
        twins = make_twins(scene) if scene.hardware == "twins" else None
        graph = graph_class(wall_clock=scene.hardware != "sim",
                            parameters={n.name: n.parameters for n in scene.nodes})
        try:
            for node in scene.nodes:
                shell = node.kind.load()
                if node.kind.port:
                    shell = partial(shell, port=twins.pump_port if node.kind.port == "pump"
                                    else twins.sensor_port)
                graph.add_node(shell, node.name)
                if node in wanted:
                    found[node.kind.name] = graph.nodes[node.name][1].record
        finally:
            graph.shutdown()
    with tempfile.TemporaryDirectory() as folder:   # replay: a log to publish
        log = Path(folder) / "log.csv"
        log.write_text("t_s,volume_ml,pressure_kpa\n0,0,0\n0.01,0.001,0.01\n")
        graph = graph_class(parameters={"replay": {"log": str(log)}})
        try:
            graph.add_node(NODE_KINDS["replay"].load(), "replay")
            found["replay"] = graph.nodes["replay"][1].record
        finally:
            graph.shutdown()
    return {name: found[name] for name in NODE_KINDS if name in found}


def _cell(value) -> str:
    return str(value).replace("|", "\\|").replace("\n", " ") or "-"


def _table(headers, rows) -> list[str]:
    """A Markdown table (the page is MyST: nested content is parsed as Markdown)."""
    if not rows:
        return ["(none)", ""]
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return lines + [""]


def reference_markdown() -> list[str]:
    from muaori_ros.nodes.registry import NODE_KINDS

    lines: list[str] = []
    for name, record in declared_by_kind().items():
        kind = NODE_KINDS[name]
        module = kind.load().__module__
        doc = (__import__(module, fromlist=["_"]).__doc__ or "").strip().splitlines()
        lines += [f"## {name}", "",
                  f"`ros2 run muaori_ros {name}` (`python3 -m {module}`). "
                  + (doc[0] if doc else ""), ""]
        lines += ["**Parameters**", ""]
        lines += _table(["name", "default", "description"],
                        [(f"`{p}`", f"`{d!r}`", text) for p, d, text in record["parameters"]])
        topics = [(f"`{t.name}`", f"`{t.type}`", "publishes") for t in record["publishes"]]
        topics += [(f"`{t.name}`", f"`{t.type}`", "subscribes") for t in record["subscribes"]]
        lines += ["**Topics**", ""] + _table(["topic", "type", "direction"], sorted(set(topics)))
        calls = [(f"`{s.name}`", f"`{s.type}`", "service") for s in record["services"]]
        calls += [(f"`{a.name}`", f"`{a.type}`", "action") for a in record["actions"]]
        if calls:
            lines += ["**Services and actions**", ""] + _table(["name", "type", "kind"], calls)
    return lines


def scenes_markdown() -> list[str]:
    """The shipped scenes, from their files: name, what it does, design, hardware, what ends it."""
    from muaori_ros.scene import load_scene, shipped_scenes

    rows = []
    for name in shipped_scenes():
        scene = load_scene(name)
        nodes_ = ", ".join(node.name for node in scene.nodes)
        rows.append((f"`{name}`", scene.description, f"`{scene.design}`", scene.hardware,
                     f"{scene.until} finishes, or {scene.duration_s:g} s" if scene.until
                     else f"{scene.duration_s:g} s", nodes_))
    return _table(["scene", "what it runs", "design", "hardware", "ends when", "nodes"], rows)


class SceneTable(Directive):
    has_content = False

    def run(self):
        container = nodes.section()
        container.document = self.state.document
        self.state.nested_parse(StringList(scenes_markdown()), self.content_offset, container)
        return container.children


class NodeReference(Directive):
    has_content = False

    def run(self):
        container = nodes.section()
        container.document = self.state.document
        self.state.nested_parse(StringList(reference_markdown()), self.content_offset, container)
        return container.children


def setup(app):
    app.add_directive("muaori-nodes", NodeReference)
    app.add_directive("muaori-scenes", SceneTable)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
