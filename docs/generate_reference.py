"""The reference of every ROS node (docs/nodes.md) and the table of shipped scenes
(docs/running.md), generated from the code and the scene files into the pages themselves, so
that a plain clone's markdown (GitHub, an editor) shows them as the built docs do.

`python docs/generate_reference.py` rewrites the text between each page's GENERATED and END
markers; tests/test_docs.py fails when a page and the code disagree.

The node reference builds each node kind the way `muaori run` does (in a local
graph, with the parameters of a shipped scene that starts it) on a runtime that records what
the node declares: its parameters (name, default, description), the topics it publishes and
subscribes, its services and actions. So the reference is what the nodes declare, never a
second copy of it.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path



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


DOCS = Path(__file__).resolve().parent
GENERATED = ("<!-- generated from the code by `python docs/generate_reference.py` "
             "(edit the code, not this text) -->")
END = "<!-- end of generated text -->"


def generated_sections() -> dict[str, list[str]]:
    """Each page's generated text, by file name under docs/."""
    return {"nodes.md": reference_markdown(), "running.md": scenes_markdown()}


def with_generated(page_text: str, lines: list[str]) -> str:
    """The page with the text between its markers replaced by `lines`."""
    head, found, rest = page_text.partition(GENERATED + "\n")
    old, found_end, tail = rest.partition(END)
    if not found or not found_end:
        raise ValueError("the page has no GENERATED ... END markers")
    return head + GENERATED + "\n\n" + "\n".join(lines).strip() + "\n\n" + END + tail


def main() -> None:
    for name, lines in generated_sections().items():
        path = DOCS / name
        text = path.read_text()
        new = with_generated(text, lines)
        if new != text:
            path.write_text(new)
            print(f"{path}: rewritten")


if __name__ == "__main__":
    sys.path.insert(0, str(DOCS.parent))
    main()
