"""Node `markers`: what RViz shows of the actuator, on `/muaori/markers` (MarkerArray).

The caps' hexagons and the tip are the forward model of the estimator's believed state at
its measured pressure (`/muaori/state`); the tip's path is the last `path_length` of those
tips; the targets are the points sent on `/muaori/target` and the goal tip of every plan on
`/muaori/plan`. All in metres in `frame_id` (the actuator's base frame).

Every `period_s` of the node's clock (2 Hz by default: what a person watching RViz follows)
the node publishes, but only when the drawing changed: the tip moved by `min_step_mm` or
more, or a target came. The topic is latched, so a viewer that joins late gets the last
drawing. The path keeps a tip when it is `path_step_mm` (1 mm) or more from the last one
kept, and always ends at the tip drawn: on a stack a fifth of a metre tall the line looks
the same as one through every tip, and a long run's path is a few hundred points, not
`path_length` (each message carries the whole path). Each kept tip becomes a message point
once, when it is added.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from .latest import Latest
from .model_parameters import actuator_from_parameters
from ..errors import MessageError, ParameterError
from ..io import messages, topics
from ..runtime.port import Runtime
from .frames import DEFAULT_FRAME

NODE_NAME = "markers"
_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


class MarkersNode:
    def __init__(self, rt: Runtime):
        self.rt = rt
        self.actuator = actuator_from_parameters(rt, NODE_NAME)
        self.frame_id = rt.parameter("frame_id", DEFAULT_FRAME, "frame of the markers")
        period_s = rt.parameter("period_s", 0.5, "publishing period (s)")
        length = rt.parameter("path_length", 2000, "tips kept for the tip path")
        self.min_step_mm = rt.parameter("min_step_mm", 0.1, "tip movement that is drawn again (mm)")
        self.path_step_mm = rt.parameter("path_step_mm", 1.0, "spacing of the tip path's kept "
                                                              "points (mm; 0 = every tip drawn)")
        if not (math.isfinite(period_s) and period_s > 0 and length >= 2):
            raise ParameterError("node markers: period_s must be > 0 and path_length >= 2")
        for name in ("min_step_mm", "path_step_mm"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ParameterError(f"node markers: {name} must be a finite number >= 0")
        edge = self.actuator.library.edge_mm
        # side 1's outward normal is +x, so the hexagon's corners sit at 30 + 60 k degrees
        angles = np.radians(30.0 + 60.0 * np.arange(6))
        self.outline = np.stack([edge * np.cos(angles), edge * np.sin(angles), np.zeros(6)], axis=1)
        self._belief = Latest(messages.read_actuator_state)   # read when drawn
        self.targets: list[tuple[float, float, float]] = []
        self.path: deque = deque(maxlen=int(length))   # kept tips as Point messages, built once each
        self._kept: tuple | None = None                  # the last kept tip (mm)
        self._drawing = None                             # the MarkerArray, drawn again each time
        self._drawn: tuple | None = None                 # (tip, number of targets) last published
        self.publisher = rt.publisher(topics.MARKERS)
        rt.subscription(topics.STATE, self._on_state)
        rt.subscription(topics.TARGET, self._on_target)
        rt.subscription(topics.PLAN, self._on_plan)
        rt.timer(period_s, self._publish)

    def _on_state(self, message) -> None:
        self._belief.take(message)

    def _on_target(self, message) -> None:
        try:
            frame, xyz = messages.read_point_stamped(message)
        except MessageError:
            return   # the planner logs the rejection; nothing to draw
        if frame == self.frame_id:
            self.targets.append(tuple(xyz))

    def _on_plan(self, message) -> None:
        tip = messages.point_mm(message.predicted_tip)
        if np.all(np.isfinite(tip)):
            self.targets.append(tuple(tip))

    def _publish(self) -> None:
        belief = self._belief.value
        if belief is None or not math.isfinite(belief.pressure_kpa):
            return
        floats = self.actuator.cap_frames_floats(belief.state, belief.pressure_kpa)
        tip = floats[-1][1] if floats else (0.0, 0.0, 0.0)
        if self._drawn is not None and len(self.targets) == self._drawn[1] and \
                math.dist(tip, self._drawn[0]) < self.min_step_mm:
            return   # nothing a viewer would see has changed; the latched drawing stands
        self._drawn = (tuple(tip), len(self.targets))
        # every cap's outline at once: the base cap, then each module's top (R, centroid)
        rotations = np.array([_IDENTITY] + [rotation for rotation, _ in floats])
        positions = np.array([(0.0, 0.0, 0.0)] + [position for _, position in floats])
        outlines = positions[:, None, :] + self.outline @ rotations.transpose(0, 2, 1)
        path = self._path_to(tip)
        if self._drawing is None:
            self._drawing = messages.actuator_markers(
                self.rt.now_s(), self.frame_id, outlines, tip, self.targets, tip_path_points=path)
        else:   # the same markers drawn again (publishing copies them at once)
            messages.redraw_actuator_markers(self._drawing, self.rt.now_s(), self.frame_id,
                                             outlines, tip, self.targets, tip_path_points=path)
        self.publisher.publish(self._drawing)

    def _path_to(self, tip) -> list:
        """The kept path, the tip kept if it is far enough from the last kept one, ending at the tip."""
        point = messages.point_m(tip)
        if self._kept is None or math.dist(tip, self._kept) >= self.path_step_mm:
            self.path.append(point)
            self._kept = tuple(tip)
            return list(self.path)
        return [*self.path, point]


def main(args: list[str] | None = None) -> int:
    from ..runtime.ros import run_node
    return run_node(MarkersNode, NODE_NAME, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
