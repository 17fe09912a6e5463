"""Run a scene in-process: build the local graph from the scene's node list, record a bag.

`hardware: sim` runs on the simulated clock (as fast as the machine allows, deterministic);
`twins` and `serial` run on the wall clock, the twins' plant advancing `twin_time_scale`
times faster than the wall; a twins scene that gives its plant (`twin:`) runs its graph on
the plant's time, so its stamps and periods are the plant's, as on the simulator. A node fault -- an error a node logs (the pump's safety stop,
a lost device) or a fault a node reports (the sequencer's) -- is the run's outcome: it is
named in the report's `stopped` and listed in `faults`. Whatever ends the run -- its length, the `until` node
finishing, an error, Ctrl-C or SIGTERM -- every node's shutdown runs (the pump stops) and
the bag is closed; a bag cut by a harder death is still readable (muaori_ros.io.bag).

Live mode (`LiveOptions`) adds the `live` node first (so it sees every message from the
start; it changes no other node's events) and, for a simulated scene, paces the simulated
clock to the wall. The run then does not end when the `until` node finishes -- the scene's
own targets done, a viewer may send more -- but at its duration or on Ctrl-C.
"""
from __future__ import annotations

import logging
import signal
import shutil
import time
from contextlib import contextmanager
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Callable

from .errors import SceneError
from .io import messages, topics
from .io.bag import BagRecorder
from . import units
from .runtime.local import LocalGraph, SimClock
from .scene import Scene, SceneNode

log = logging.getLogger(__name__)


@dataclass
class Twins:
    """The serial twins of pump and sensor on one real-time plant, reached without a port."""

    plant: Any
    pump_port: Any
    sensor_port: Any
    clock: Any = None        # the graph's clock: the plant's time (scenes with `twin:`)

    @property
    def simulated(self) -> bool:
        """The graph owns the clock (`twin_clock: simulated`): plant and twins read it."""
        return self.clock is not None and not self.clock.wall


def make_twins(scene: Scene) -> Twins:
    from .model.actuator import load_actuator
    from sim_driver.direct_port import DirectPort
    from sim_driver.plant import Plant
    from sim_driver.pump_twin import UltraPumpTwin
    from sim_driver.realtime import PlantClock, RealTimePlant
    from sim_driver.sensor_twin import AdcBridgeTwin
    if not scene.design:
        raise SceneError(f"scene {scene.path}: hardware: twins needs a design for the plant")
    if scene.twin is not None:      # the plant as the sim node would build it from these
        from .nodes.sim import plant_scene
        sim = plant_scene(scene.twin_parameter, f"scene {scene.path}: twin")
        plant, sensor, seed = sim.plant(), sim.sensor, sim.seed
    else:
        plant, sensor, seed = Plant(load_actuator(scene.design, scene.library), seed=scene.seed), None, scene.seed
    if scene.twin_clock == "simulated":
        # One simulated clock the graph owns: the plant runs on it (a plant second a graph
        # second) and the twins answer and sample on it; the drivers' read timeouts stay on
        # the wall (DirectPort), so a loaded machine makes the run slower, never different.
        clock = SimClock()
        now_s = partial(_clock_seconds, clock)
        plant = RealTimePlant(plant, 1.0, clock=now_s)
        ports = [DirectPort(device, device_clock=now_s) for device in
                 (UltraPumpTwin(plant), AdcBridgeTwin(plant, sensor, seed=seed))]
        return Twins(plant, *ports, clock)
    plant = RealTimePlant(plant, scene.twin_time_scale)
    return Twins(plant, DirectPort(UltraPumpTwin(plant)), DirectPort(AdcBridgeTwin(plant, sensor, seed=seed)),
                 PlantClock(plant) if scene.twin is not None else None)


def _clock_seconds(clock) -> float:
    return clock.now_ns / units.NS_PER_S


@dataclass(frozen=True)
class LiveOptions:
    """`muaori run --live`: where the live server listens and how fast a sim scene runs."""

    host: str
    port: int
    speed: float = 1.0       # simulated seconds per wall second (sim scenes)

    def node(self, scene: Scene) -> SceneNode:
        from .nodes.registry import NODE_KINDS
        if "live" in {node.name for node in scene.nodes}:
            raise SceneError(f"scene {scene.path} already has a node named 'live'; "
                             "run it without --live")
        return SceneNode("live", NODE_KINDS["live"], {
            "host": self.host, "port": self.port, "sim_clock": scene.hardware == "sim",
            # in-process publishers connect at once: a watch-only run adds no topic to the bag
            "lazy_publishers": True})

    def clock(self, scene: Scene):
        if scene.hardware != "sim":
            return None      # twins and hardware run on the wall clock already
        from .runtime.paced_clock import PacedSimClock
        return PacedSimClock(self.speed)


def build_graph(scene: Scene, recorder: BagRecorder | None = None,
                twins: Twins | None = None, live: LiveOptions | None = None,
                delivery: str = "copy") -> LocalGraph:
    nodes = ((live.node(scene),) if live else ()) + scene.nodes
    clock = (live.clock(scene) if live else None) or (twins.clock if twins is not None else None)
    graph = LocalGraph(wall_clock=scene.hardware != "sim", recorder=recorder,
                       parameters={node.name: node.parameters for node in nodes},
                       clock=clock, delivery=delivery)
    try:
        for node in nodes:
            shell = node.kind.load()
            if node.kind.port and twins is not None:
                shell = partial(shell, port=twins.pump_port if node.kind.port == "pump" else twins.sensor_port)
            instance = graph.add_node(shell, node.name)
            if node.kind.port == "sensor" and twins is not None and twins.simulated:
                instance.reader.clock = graph.now_s   # a sample's age in the time it arrived in
        unknown = _unknown_parameters(graph, scene.shared_parameters)
        if unknown:
            raise SceneError(f"scene {scene.path}: unknown parameter(s) " + "; ".join(
                f"{name}: {', '.join(keys)}" for name, keys in unknown.items()))
    except BaseException:
        graph.shutdown()
        raise
    return graph


def _unknown_parameters(graph: LocalGraph, shared: frozenset) -> dict[str, list[str]]:
    """Parameters no node declared: a node's own, or a shared one that no node of the scene
    takes (each node takes the shared parameters it declares and leaves the others)."""
    declared = {name for _, runtime in graph.nodes.values() for name in runtime.declared}
    unknown = graph.unknown_parameters(shared)
    if shared - declared:
        unknown["(shared)"] = sorted(shared - declared)
    return unknown


class _FaultLog(logging.Handler):
    """Collects the errors the nodes log (logger muaori.node.<name>) with the graph time."""

    PREFIX = "muaori.node."

    def __init__(self, now_s: Callable[[], float]):
        super().__init__(logging.ERROR)
        self.now_s = now_s
        self.faults: list[dict] = []

    def emit(self, record: logging.LogRecord) -> None:
        node = record.name[len(self.PREFIX):] if record.name.startswith(self.PREFIX) else record.name
        self.faults.append({"node": node, "kind": "error", "message": record.getMessage(),
                            "t_s": self.now_s()})


@contextmanager
def _collect_node_faults(now_s: Callable[[], float]):
    handler = _FaultLog(now_s)
    logger = logging.getLogger(_FaultLog.PREFIX.rstrip("."))
    logger.addHandler(handler)
    try:
        yield handler.faults
    finally:
        logger.removeHandler(handler)


def is_failure(fault: dict) -> bool:
    """A fault that fails the run: all but a cancellation (Ctrl-C, shutdown)."""
    return fault.get("kind") != "cancelled"


@contextmanager
def _sigterm_as_interrupt():
    """SIGTERM ends the run like Ctrl-C, so shutdown still stops the pump."""
    def handler(signum, frame):
        raise KeyboardInterrupt
    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@dataclass(frozen=True)
class Progress:
    """Where a run is: its time against its length, and against the end that will stop it
    when the scene has an `until` node that can tell (`progress()` -> done, total, what:
    the planner's predicted seconds, the sweep's planned volume)."""

    elapsed_s: float
    duration_s: float
    until: tuple[float, float, str] | None = None


def _discard_empty_run(recorder: BagRecorder, bag_path: Path, made_dir: Path | None) -> None:
    """Take back the bag (and the run folder) this run created, if not one message went in:
    a run that could not start leaves nothing that blocks the same --out next time."""
    if any(recorder.counts.values()):
        return
    shutil.rmtree(bag_path, ignore_errors=True)
    if made_dir is not None:
        try:
            made_dir.rmdir()        # only if empty
        except OSError:
            pass


def run_scene(scene: Scene, out_dir: Path, *, duration_s: float | None = None,
              progress: Callable[[Progress], None] | None = None,
              measure_nodes: bool = False, live: LiveOptions | None = None,
              announce: Callable[[str], None] | None = None, delivery: str = "copy") -> dict:
    """Run the scene; `progress` is called as the run starts (the graph built) and after every
    slice of the run (about one second of its clock, never more than a twentieth of it).

    `wall_seconds` in the report is the run's own wall time, from building the graph to the
    bag closed; importing the node modules, building the message types with their generated
    code (`messages.prepare`, once per process) and opening the bag come before it
    (`startup_seconds`), as a CLI's start does. With `measure_nodes` the report also has
    `node_cpu_seconds`: CPU time per node and for the bus (bench/closed_loop.py). With `live`
    the graph is served to viewers and runs paced to the wall; it keeps going after the `until`
    node finishes (the viewer may send more targets) until its length or Ctrl-C. `delivery`
    is the local graph's (LocalGraph): "cdr" is the reference the default is tested against."""
    duration = scene.duration_s if duration_s is None else duration_s
    startup = time.monotonic()
    made_out_dir = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    bag_path = (out_dir / "bag").absolute()
    for node in scene.nodes:
        node.kind.load()          # imports only (scipy and friends): not the run's time
    # The message types and their generated (de)serialisers: built once per process, like
    # the imports; part of the start, not of the run.
    messages.prepare(topic.type for topic in topics.TOPICS)
    twins = make_twins(scene) if scene.hardware == "twins" else None
    recorder = BagRecorder(bag_path, {"muaori.scene": scene.name, "muaori.design": scene.design,
                                      "muaori.hardware": scene.hardware})
    wall_start, cpu_start = time.monotonic(), time.process_time()
    startup = wall_start - startup
    stopped = "duration"
    graph = None
    clock = [lambda: 0.0]   # the run time the fault log stamps (the graph may not exist yet)
    with _collect_node_faults(lambda: clock[0]()) as logged:
        try:
            graph = build_graph(scene, recorder, twins, live, delivery)
            if measure_nodes:
                graph.measure_nodes()
            if live and announce:
                announce(f"live view on ws://{graph.nodes['live'][0].address} (Foxglove WebSocket)")
            start = graph.now_s()
            clock[0] = lambda: graph.now_s() - start
            step = min(1.0, duration / 20)
            with _sigterm_as_interrupt():
                try:
                    until = graph.nodes[scene.until][0] if scene.until else None
                    tour_progress = getattr(until, "progress", lambda: None)

                    def where():
                        # a live run goes on after the tour (viewer targets) until its length
                        if live and getattr(until, "finished", False):
                            return None
                        return tour_progress()
                    if progress:        # the graph is built: the run starts now
                        progress(Progress(0.0, duration, where()))
                    while graph.now_s() - start < duration - 1e-9:
                        graph.run_until(min(start + duration, graph.now_s() + step))
                        if progress:
                            progress(Progress(graph.now_s() - start, duration, where()))
                        if until is not None and not live and getattr(until, "finished", False):
                            stopped = f"{scene.until} finished"
                            break
                except KeyboardInterrupt:
                    stopped = "interrupted"
            sim_seconds = graph.now_s() - start
        finally:
            try:
                if graph is not None:
                    graph.shutdown()
            finally:
                recorder.close()
                if graph is None:   # nothing started (a live port taken, a bad node parameter)
                    _discard_empty_run(recorder, bag_path, out_dir if made_out_dir else None)
    report = {"scene": scene.name, "hardware": scene.hardware, "bag": str(bag_path),
              "topics": dict(sorted(recorder.counts.items())), "sim_seconds": sim_seconds,
              "wall_seconds": time.monotonic() - wall_start, "startup_seconds": startup,
              # the process's CPU time over the same span: what a busy machine does not inflate
              "cpu_seconds": time.process_time() - cpu_start,
              "stopped": stopped,
              "nodes": list(graph.nodes) if graph is not None else [node.name for node in scene.nodes]}
    if twins is not None:
        report["plant_seconds"] = twins.plant.plant.t_s
    if graph.node_seconds is not None:
        report["node_cpu_seconds"] = dict(graph.node_seconds.most_common())
    reported = []
    for name, (instance, _) in graph.nodes.items():
        if hasattr(instance, "plant"):
            report.setdefault("sim", {})[name] = instance.plant.describe()
        if callable(getattr(instance, "report", None)):   # nodes that summarise their run
            summary = dict(instance.report())
            reported += [{"node": name, **fault} for fault in summary.pop("faults", [])]
            report.update(summary)
    faults = sorted(reported + logged, key=lambda f: f.get("t_s", 0.0))
    report["faults"] = faults
    failures = [f for f in faults if is_failure(f)]
    if failures:
        # The first failure is what stopped the run doing its job; what ended the loop follows.
        report["stopped"] = f"fault: {failures[0]['node']}: {failures[0]['message']} (then {stopped})"
    report["failed"] = bool(failures)
    return report
