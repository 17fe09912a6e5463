"""The one mapping between the stack's domain values and its ROS messages.

Messages are the rosbags typestore's dataclasses (exactly the fields rosidl generates from
msg_defs/), carry SI units (Pa, m^3, m^3/s, m, s), and serialise to real CDR. Domain values
use the model's units (kPa, mL, mL/min, mm, s); the conversion happens here and nowhere else.
Node shells build and read messages only through these functions; add a function here when
a node needs a new one rather than filling fields by hand elsewhere.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Iterable, Sequence

import numpy as np
from rosbags.interfaces import Nodetype

from .. import units
from ..errors import MessageError
from .cdr_copy import cdr_copy
from .cdr_serialize import serialize_cdr
from .typestore import typestore

GAUGE_PRESSURE = "muaori_msgs/msg/GaugePressure"
PUMP_COMMAND = "muaori_msgs/msg/PumpCommand"
PUMP_STATUS = "muaori_msgs/msg/PumpStatus"
SNAP_EVENT = "muaori_msgs/msg/SnapEvent"
ACTUATOR_STATE = "muaori_msgs/msg/ActuatorState"
PATH_WAYPOINT = "muaori_msgs/msg/PathWaypoint"
PRESSURE_PATH = "muaori_msgs/msg/PressurePath"
PLAN_PATH = "muaori_msgs/srv/PlanPath"
REACH_TARGET = "muaori_msgs/action/ReachTarget"
FLUID_PRESSURE = "sensor_msgs/msg/FluidPressure"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
CLOCK = "rosgraph_msgs/msg/Clock"
STRING = "std_msgs/msg/String"

_NUMPY_DTYPES = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8,
                 "uint8": np.uint8, "int16": np.int16, "uint16": np.uint16, "int32": np.int32,
                 "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64,
                 "float32": np.float32, "float64": np.float64}


# -- generic: defaults, CDR, constants ---------------------------------------------------------
def _default_value(desc) -> Any:
    kind, detail = desc
    if kind == Nodetype.BASE:
        name = detail[0]
        if name == "string":
            return ""
        if name == "bool":
            return False
        return 0.0 if name.startswith("float") else 0
    if kind == Nodetype.NAME:
        return make(detail)
    sub, length = detail
    if sub[0] == Nodetype.BASE and sub[1][0] in _NUMPY_DTYPES:
        size = length if kind == Nodetype.ARRAY else 0
        return np.zeros(size, dtype=_NUMPY_DTYPES[sub[1][0]])
    return [_default_value(sub) for _ in range(length if kind == Nodetype.ARRAY else 0)]


@lru_cache(maxsize=None)
def _layout(typename: str) -> tuple[type, frozenset, tuple[tuple[str, Any, bool], ...]]:
    """(class, field names, (name, default, is_factory) per field) of a message type, once.

    Immutable defaults (numbers, strings) are shared; arrays and nested messages are built
    fresh for every message (is_factory), as rosidl's constructors do."""
    store = typestore()
    try:
        _, defs = store.fielddefs[typename]
        cls = store.types[typename]
    except KeyError:
        raise MessageError(f"unknown message type {typename!r}") from None
    fields = []
    for name, desc in defs:
        if desc[0] == Nodetype.BASE:
            fields.append((name, _default_value(desc), False))
        else:
            fields.append((name, lambda desc=desc: _default_value(desc), True))
    return cls, frozenset(name for name, _, _ in fields), tuple(fields)


def make(typename: str, **fields: Any) -> Any:
    """A message of `typename` with every field not given at its rosidl default."""
    cls, names, layout = _layout(typename)
    if len(fields) == len(names) and names.issuperset(fields):
        return cls(**fields)            # every field given (the builders below, mostly)
    if not names.issuperset(fields):
        unknown = set(fields) - names
        raise MessageError(f"{typename} has no field(s) {', '.join(sorted(unknown))}")
    values = {}
    for name, default, factory in layout:
        if name in fields:
            values[name] = fields[name]
        else:
            values[name] = default() if factory else default
    return cls(**values)


def prepare(typenames: Iterable[str]) -> None:
    """Build the typestore and the code rosbags, cdr_serialize and cdr_copy generate for these types now
    (once per process, as imports are), not at their first message."""
    from .cdr_copy import copier
    from .cdr_serialize import serializer
    store = typestore()
    for typename in typenames:
        store.get_msgdef(typename)
        serializer(typename)
        copier(typename)


def type_name(message: Any) -> str:
    try:
        return message.__msgtype__
    except AttributeError:
        raise MessageError(f"{type(message).__name__} is not a typestore message") from None


def serialize(message: Any, typename: str | None = None) -> bytes:
    """CDR bytes (with encapsulation header) exactly as a ROS publisher sends them (and as
    rosbags writes them: `cdr_serialize`, held to it type by type)."""
    typename = typename or type_name(message)
    try:
        return serialize_cdr(message, typename)
    except (TypeError, ValueError, AttributeError, KeyError, OverflowError, IndexError,
            struct.error) as exc:
        raise MessageError(f"cannot serialise {typename}: {exc}") from exc


def deserialize(data: bytes | memoryview, typename: str) -> Any:
    try:
        return typestore().deserialize_cdr(data, typename)
    except Exception as exc:  # noqa: BLE001 - rosbags raises struct.error, IndexError, ... on bad bytes
        raise MessageError(f"bytes are not a valid {typename}: {exc}") from exc


def constant(typename: str, name: str) -> int | float | str:
    consts, _ = typestore().fielddefs[typename]
    for const_name, _, value in consts:
        if const_name == name:
            return value
    raise MessageError(f"{typename} has no constant {name}")


@lru_cache(maxsize=None)
def constants(typename: str, prefix: str) -> dict[str, int]:
    """Constants whose name starts with prefix, e.g. the STATUS_* of GaugePressure (read-only)."""
    consts, _ = typestore().fielddefs[typename]
    return {name[len(prefix):].lower(): value for name, _, value in consts if name.startswith(prefix)}


@lru_cache(maxsize=None)
def constant_names(typename: str, prefix: str) -> dict[int, str]:
    """The inverse of `constants`: value -> lower-case name (read-only)."""
    return {value: name for name, value in constants(typename, prefix).items()}


# -- time ---------------------------------------------------------------------------------------
def stamp(t_s: float) -> Any:
    """builtin_interfaces/Time for a time in seconds (sim or epoch time); t_s must be >= 0."""
    if not math.isfinite(t_s) or t_s < 0:
        raise MessageError(f"a stamp needs a finite time >= 0 s, got {t_s!r}")
    t_ns = units.seconds_to_ns(t_s)
    return _layout("builtin_interfaces/msg/Time")[0](sec=t_ns // units.NS_PER_S,
                                                     nanosec=t_ns % units.NS_PER_S)


def stamp_ns(time_msg: Any) -> int:
    return int(time_msg.sec) * units.NS_PER_S + int(time_msg.nanosec)


def seconds(time_msg: Any) -> float:
    return units.ns_to_seconds(stamp_ns(time_msg))


def duration(t_s: float) -> Any:
    t_ns = units.seconds_to_ns(t_s) if math.isfinite(t_s) else 0
    return make("builtin_interfaces/msg/Duration", sec=t_ns // units.NS_PER_S,
                nanosec=t_ns % units.NS_PER_S)


def header(t_s: float, frame_id: str = "") -> Any:
    return _layout("std_msgs/msg/Header")[0](stamp=stamp(t_s), frame_id=frame_id)


def point_m(xyz_mm: Sequence[float]) -> Any:
    x, y, z = xyz_mm
    return _layout("geometry_msgs/msg/Point")[0](x=units.mm_to_m(float(x)), y=units.mm_to_m(float(y)),
                                                 z=units.mm_to_m(float(z)))


def point_mm(point: Any) -> np.ndarray:
    return np.array([units.m_to_mm(point.x), units.m_to_mm(point.y), units.m_to_mm(point.z)])


# -- pressure -----------------------------------------------------------------------------------
PRESSURE_STATUS = ("valid", "saturated_high", "saturated_low", "stale", "fault")


@dataclass(frozen=True)
class PressureReading:
    t_s: float
    pressure_kpa: float      # NaN unless status == "valid"
    variance_kpa2: float     # 0 = unknown
    status: str

    @property
    def valid(self) -> bool:
        return self.status == "valid"


def gauge_pressure(t_s: float, pressure_kpa: float, variance_kpa2: float = 0.0,
                   status: str = "valid", frame_id: str = "") -> Any:
    """GaugePressure; a reading that is not valid never carries a number (NaN)."""
    codes = constants(GAUGE_PRESSURE, "STATUS_")
    if status not in codes:
        raise MessageError(f"pressure status must be one of {', '.join(codes)}, got {status!r}")
    if status == "valid" and not math.isfinite(pressure_kpa):
        raise MessageError(f"a valid pressure must be finite, got {pressure_kpa!r}")
    value = units.kpa_to_pa(pressure_kpa) if status == "valid" else math.nan
    return make(GAUGE_PRESSURE, header=header(t_s, frame_id), gauge_pressure=value,
                variance=variance_kpa2 * units.PA_PER_KPA ** 2, status=codes[status])


def read_gauge_pressure(message: Any) -> PressureReading:
    names = constant_names(GAUGE_PRESSURE, "STATUS_")
    status = names.get(int(message.status), "fault")
    value = units.pa_to_kpa(message.gauge_pressure)
    if status == "valid" and not math.isfinite(value):
        status = "fault"
    return PressureReading(seconds(message.header.stamp), value if status == "valid" else math.nan,
                           message.variance / units.PA_PER_KPA ** 2, status)


def fluid_pressure(t_s: float, pressure_kpa: float, ambient_kpa: float,
                   variance_kpa2: float = 0.0, frame_id: str = "") -> Any:
    """sensor_msgs/FluidPressure is absolute: gauge plus the configured ambient, in Pa."""
    if not (math.isfinite(pressure_kpa) and math.isfinite(ambient_kpa) and ambient_kpa > 0):
        raise MessageError("FluidPressure needs a finite gauge pressure and a positive ambient, "
                           f"got {pressure_kpa!r} and {ambient_kpa!r} kPa")
    return make(FLUID_PRESSURE, header=header(t_s, frame_id),
                fluid_pressure=units.kpa_to_pa(pressure_kpa + ambient_kpa),
                variance=variance_kpa2 * units.PA_PER_KPA ** 2)


# -- pump ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PumpCommand:
    t_s: float
    mode: str                # "stop", "flow", "reset" or "halt"
    flow_ml_min: float       # + infuses, - withdraws; 0 unless mode == "flow"


def clock(t_s: float) -> Any:
    """/clock: the graph's simulated time (rosgraph_msgs/Clock), followed with use_sim_time."""
    return make(CLOCK, clock=stamp(t_s))


def pump_command(t_s: float, mode: str, flow_ml_min: float = 0.0) -> Any:
    codes = constants(PUMP_COMMAND, "MODE_")
    if mode not in codes:
        raise MessageError(f"pump command mode must be one of {', '.join(codes)}, got {mode!r}")
    return make(PUMP_COMMAND, header=header(t_s), mode=codes[mode],
                flow_rate=units.ml_min_to_m3_s(flow_ml_min))


def read_pump_command(message: Any) -> PumpCommand:
    """The command as domain values; MessageError for an unknown mode or a non-finite rate."""
    names = constant_names(PUMP_COMMAND, "MODE_")
    mode = names.get(int(message.mode))
    if mode is None:
        raise MessageError(f"pump command has unknown mode {int(message.mode)}")
    flow = float(message.flow_rate)
    if not math.isfinite(flow):
        raise MessageError(f"pump command has a non-finite flow rate {flow!r} m^3/s")
    return PumpCommand(seconds(message.header.stamp), mode,
                       units.m3_s_to_ml_min(flow) if mode == "flow" else 0.0)


@dataclass(frozen=True)
class PumpStatus:
    t_s: float
    state: str
    flow_ml_min: float
    pumped_volume_ml: float
    syringe_remaining_ml: float
    fault: str


def pump_status(t_s: float, state: str, flow_ml_min: float, pumped_volume_ml: float,
                syringe_remaining_ml: float = math.nan, fault: str = "") -> Any:
    codes = constants(PUMP_STATUS, "STATE_")
    if state not in codes:
        raise MessageError(f"pump state must be one of {', '.join(codes)}, got {state!r}")
    return make(PUMP_STATUS, header=header(t_s), state=codes[state],
                flow_rate=units.ml_min_to_m3_s(flow_ml_min),
                pumped_volume=units.ml_to_m3(pumped_volume_ml),
                syringe_remaining=units.ml_to_m3(syringe_remaining_ml), fault=fault)


def read_pump_status(message: Any) -> PumpStatus:
    names = constant_names(PUMP_STATUS, "STATE_")
    return PumpStatus(seconds(message.header.stamp), names.get(int(message.state), "lost"),
                      units.m3_s_to_ml_min(message.flow_rate), units.m3_to_ml(message.pumped_volume),
                      units.m3_to_ml(message.syringe_remaining), message.fault)


# -- snaps --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SnapRecord:
    t_s: float
    direction: str           # "+" out, "-" in
    unit: int                # -1 unknown
    group: int               # -1 unattributed
    delta_mm: float          # NaN unattributed
    pressure_kpa: float
    pressure_before_kpa: float
    pressure_after_kpa: float
    pumped_volume_ml: float
    confidence: float


def snap_event(t_s: float, direction: str, pressure_kpa: float, *, unit: int = -1,
               group: int = -1, delta_mm: float = math.nan,
               pressure_before_kpa: float = math.nan, pressure_after_kpa: float = math.nan,
               pumped_volume_ml: float = math.nan, confidence: float = 1.0) -> Any:
    if direction not in ("+", "-"):
        raise MessageError(f"snap direction must be '+' (out) or '-' (in), got {direction!r}")
    code = constant(SNAP_EVENT, "DIRECTION_OUT" if direction == "+" else "DIRECTION_IN")
    return make(SNAP_EVENT, header=header(t_s), direction=code, unit=unit, group=group,
                panel_depth=units.mm_to_m(delta_mm),
                gauge_pressure=units.kpa_to_pa(pressure_kpa),
                gauge_pressure_before=units.kpa_to_pa(pressure_before_kpa),
                gauge_pressure_after=units.kpa_to_pa(pressure_after_kpa),
                pumped_volume=units.ml_to_m3(pumped_volume_ml), confidence=confidence)


def snap_event_from_plant(event: Any, *, group: int = -1, pumped_volume_ml: float = math.nan,
                          t_offset_s: float = 0.0) -> Any:
    """SnapEvent from the simulator's `SnapEvent(t_s, unit, delta_mm, direction, pressure_kpa)`;
    the stamp is t_offset_s + the plant's time (the plant starts at 0)."""
    return snap_event(t_offset_s + event.t_s, event.direction, event.pressure_kpa, unit=event.unit,
                      group=group, delta_mm=event.delta_mm, pumped_volume_ml=pumped_volume_ml)


def read_snap_event(message: Any) -> SnapRecord:
    return SnapRecord(seconds(message.header.stamp), "+" if message.direction > 0 else "-",
                      int(message.unit), int(message.group), units.m_to_mm(message.panel_depth),
                      units.pa_to_kpa(message.gauge_pressure),
                      units.pa_to_kpa(message.gauge_pressure_before),
                      units.pa_to_kpa(message.gauge_pressure_after),
                      units.m3_to_ml(message.pumped_volume), float(message.confidence))


# -- actuator state and paths -------------------------------------------------------------------
def actuator_state(t_s: float, diagram: Any, design_text: str, belief: Iterable[float],
                   pressure_kpa: float, pumped_volume_ml: float, tip_mm: Sequence[float],
                   fault_reason: str = "") -> Any:
    """ActuatorState for a belief over the diagram's states (most probable state labelled)."""
    belief = np.asarray(belief if isinstance(belief, np.ndarray) else list(belief), dtype=np.float64)
    if belief.shape != (diagram.n_states,) or not all(0.0 <= b < math.inf for b in belief.tolist()):
        raise MessageError(f"belief must be {diagram.n_states} finite probabilities >= 0")
    total = belief.sum()
    if total <= 0:
        raise MessageError("belief must not be all zero")
    belief = belief / total
    best = int(np.argmax(belief))
    return make(ACTUATOR_STATE, header=header(t_s), design=design_text,
                label=diagram.label(best), bits=best, belief=belief,
                gauge_pressure=units.kpa_to_pa(pressure_kpa),
                pumped_volume=units.ml_to_m3(pumped_volume_ml), predicted_tip=point_m(tip_mm),
                fault=bool(fault_reason), fault_reason=fault_reason)


def pressure_path(t_s: float, path: Any, diagram: Any, design_text: str, *,
                  predicted_tip_mm: Sequence[float] = (math.nan,) * 3,
                  predicted_error_mm: float = math.nan, predicted_seconds: float = math.nan,
                  pumped_volume_ml: float = math.nan) -> Any:
    """PressurePath from the model's PressurePath (muaori_ros.model.pressure_path)."""
    waypoints = [make(PATH_WAYPOINT, gauge_pressure=units.kpa_to_pa(s.setpoint_kpa),
                      expected_state=s.state_after, expected_label=diagram.label(s.state_after))
                 for s in path.sweeps]
    return make(PRESSURE_PATH, header=header(t_s), design=design_text,
                start_state=path.start_state,
                start_gauge_pressure=units.kpa_to_pa(path.start_kpa), goal_state=path.goal_state,
                goal_label=diagram.label(path.goal_state), waypoints=waypoints,
                predicted_error=units.mm_to_m(predicted_error_mm),
                predicted_tip=point_m(predicted_tip_mm),
                predicted_duration=duration(predicted_seconds),
                pumped_volume=units.ml_to_m3(pumped_volume_ml))


@dataclass(frozen=True)
class Waypoint:
    pressure_kpa: float
    expected_state: int


def read_waypoints(message: Any) -> list[Waypoint]:
    """The set-points of a PressurePath message, in kPa, with the state expected after each."""
    return [Waypoint(units.pa_to_kpa(w.gauge_pressure), int(w.expected_state))
            for w in message.waypoints]


def point_stamped(t_s: float, frame_id: str, xyz_mm: Sequence[float]) -> Any:
    return make(POINT_STAMPED, header=header(t_s, frame_id), point=point_m(xyz_mm))


def read_point_stamped(message: Any) -> tuple[str, np.ndarray]:
    """(frame_id, point in mm); MessageError for a non-finite coordinate."""
    xyz = point_mm(message.point)
    if not np.all(np.isfinite(xyz)):
        raise MessageError(f"target point must be finite, got {xyz.tolist()} mm")
    return message.header.frame_id, xyz


def restamped(message: Any, t_s: float) -> Any:
    """The same message with header.stamp set to t_s (messages without a header unchanged)."""
    header_value = getattr(message, "header", None)
    if header_value is None:
        return message
    header_value.stamp = stamp(t_s)
    return message


# -- diagnostics --------------------------------------------------------------------------------
DIAGNOSTIC_STATUS = "diagnostic_msgs/msg/DiagnosticStatus"
DIAGNOSTIC_LEVELS = ("ok", "warn", "error", "stale")


@dataclass(frozen=True)
class Diagnostic:
    level: str
    name: str
    message: str
    hardware_id: str
    values: dict


def text(data: str) -> Any:
    """std_msgs/String: a reason or a request in words (the sequencer's preempt requests)."""
    return make(STRING, data=data)


def diagnostic_status(level: str, name: str, message: str, hardware_id: str = "",
                      values: dict | None = None) -> Any:
    """DiagnosticStatus with its key/value pairs as text (what diagnostic_msgs carries)."""
    if level not in DIAGNOSTIC_LEVELS:
        raise MessageError(f"diagnostic level must be one of {', '.join(DIAGNOSTIC_LEVELS)}, got {level!r}")
    pairs = [make("diagnostic_msgs/msg/KeyValue", key=str(k), value=str(v))
             for k, v in (values or {}).items()]
    return make(DIAGNOSTIC_STATUS, level=DIAGNOSTIC_LEVELS.index(level), name=name, message=message,
                hardware_id=hardware_id, values=pairs)


def read_diagnostic_status(message: Any) -> Diagnostic:
    level = int(message.level)
    return Diagnostic(DIAGNOSTIC_LEVELS[level] if 0 <= level < len(DIAGNOSTIC_LEVELS) else "error",
                      message.name, message.message, message.hardware_id,
                      {kv.key: kv.value for kv in message.values})


# -- state belief, planning service and reach action (read side and results) ------------------
@dataclass(frozen=True)
class BeliefReading:
    t_s: float
    state: int
    probability: float       # of the most probable state
    pressure_kpa: float
    tip_mm: np.ndarray
    fault_reason: str


def read_actuator_state(message: Any) -> BeliefReading:
    belief = np.asarray(message.belief, dtype=float)
    probability = float(belief[int(message.bits)]) if 0 <= int(message.bits) < len(belief) else math.nan
    return BeliefReading(seconds(message.header.stamp), int(message.bits), probability,
                         units.pa_to_kpa(message.gauge_pressure), point_mm(message.predicted_tip),
                         message.fault_reason if message.fault else "")


def plan_request(target: Any = None, target_state: str = "") -> Any:
    """PlanPath request: a PointStamped target, or a named state (then target is left empty)."""
    fields = {"target_state": target_state}
    if target is not None:
        fields["target"] = target
    return make(f"{PLAN_PATH}_Request", **fields)


def plan_response(success: bool, message: str = "", path: Any = None) -> Any:
    fields = {"success": success, "message": message}
    if path is not None:
        fields["path"] = path
    return make(f"{PLAN_PATH}_Response", **fields)


def reach_goal(target: Any = None, target_state: str = "") -> Any:
    fields = {"target_state": target_state}
    if target is not None:
        fields["target"] = target
    return make(f"{REACH_TARGET}_Goal", **fields)


def reach_feedback(waypoint_index: int, waypoints_total: int, current_state: int,
                   pressure_kpa: float, phase: str) -> Any:
    return make(f"{REACH_TARGET}_Feedback", waypoint_index=waypoint_index,
                waypoints_total=waypoints_total, current_state=current_state,
                gauge_pressure=units.kpa_to_pa(pressure_kpa), phase=phase)


def reach_result(success: bool, message: str, diagram: Any = None, reached_state: int = 0,
                 predicted_tip_mm: Sequence[float] = (math.nan,) * 3,
                 error_mm: float = math.nan, *, outcome: str = "", probability: float = math.nan,
                 belief_fault: str = "") -> Any:
    return make(f"{REACH_TARGET}_Result", success=success, message=message,
                outcome=outcome or ("reached" if success else "not_reached"),
                reached_state=reached_state,
                reached_label=diagram.label(reached_state) if diagram is not None else "",
                probability=probability, belief_fault=belief_fault,
                predicted_tip=point_m(predicted_tip_mm), error=units.mm_to_m(error_mm))


def read_path_start(message: Any) -> tuple[int, float]:
    """(start state, start gauge pressure kPa) of a PressurePath message."""
    return int(message.start_state), units.pa_to_kpa(message.start_gauge_pressure)


# -- markers for RViz ---------------------------------------------------------------------------
MARKER = "visualization_msgs/msg/Marker"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"


@lru_cache(maxsize=None)
def _marker_template() -> Any:
    """A Marker at its defaults (texture, mesh, lifetime...): copied for each marker drawn,
    which is quicker than building its dozen nested defaults again."""
    return make(MARKER, pose=make("geometry_msgs/msg/Pose",
                                  orientation=make("geometry_msgs/msg/Quaternion", w=1.0)),
                action=constant(MARKER, "ADD"))


def _marker(t_s: float, frame_id: str, ns: str, kind: str, points: list, scale_m: float,
            rgba: tuple[float, float, float, float]) -> Any:
    marker = cdr_copy(_marker_template(), MARKER)
    marker.header, marker.ns, marker.type = header(t_s, frame_id), ns, constant(MARKER, kind)
    marker.scale = make("geometry_msgs/msg/Vector3", x=scale_m, y=scale_m, z=scale_m)
    marker.color = make("std_msgs/msg/ColorRGBA", r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
    marker.points = points
    return marker


def points_m(xyz_mm) -> list:
    """Point messages (m) of an (n, 3) array of points in mm (`point_m` of each, at once)."""
    point = _layout("geometry_msgs/msg/Point")[0]
    metres = (np.asarray(xyz_mm, dtype=float).reshape(-1, 3) * units.M_PER_MM).tolist()
    return [point(x=x, y=y, z=z) for x, y, z in metres]


# The markers of `actuator_markers`, in order: (namespace, type, scale m, colour).
ACTUATOR_MARKERS = (("caps", "LINE_LIST", 0.001, (0.2, 0.5, 0.9, 1.0)),
                    ("tip", "SPHERE_LIST", 0.004, (0.9, 0.3, 0.1, 1.0)),
                    ("targets", "SPHERE_LIST", 0.005, (0.1, 0.8, 0.2, 0.8)),
                    ("tip_path", "LINE_STRIP", 0.0008, (0.9, 0.6, 0.1, 0.8)))


def actuator_markers(t_s: float, frame_id: str, cap_outlines_mm: Sequence[np.ndarray],
                     tip_mm: Sequence[float], targets_mm: Sequence[Sequence[float]],
                     tip_path_mm: Sequence[Sequence[float]] = (), *,
                     tip_path_points: Sequence[Any] | None = None) -> Any:
    """MarkerArray: cap outlines (closed polygons, one LINE_LIST), the tip, the targets and the
    tip's path, all in metres in `frame_id`. `cap_outlines_mm`: each cap's corners, (k, 3)
    arrays or one (caps, k, 3) array.

    A caller that republishes a long path can give it as `tip_path_points`, Point messages
    it built once (`point_m`), instead of converting every point again each time."""
    points = _actuator_marker_points(cap_outlines_mm, tip_mm, targets_mm, tip_path_mm, tip_path_points)
    return make(MARKER_ARRAY, markers=[_marker(t_s, frame_id, ns, kind, drawn, scale, rgba)
                                       for (ns, kind, scale, rgba), drawn in zip(ACTUATOR_MARKERS, points)])


def redraw_actuator_markers(message: Any, t_s: float, frame_id: str, cap_outlines_mm,
                            tip_mm: Sequence[float], targets_mm: Sequence[Sequence[float]], *,
                            tip_path_points: Sequence[Any]) -> Any:
    """`message` (an `actuator_markers` MarkerArray) drawn again in place: new stamps and
    points, the rest as it was. For a publisher that keeps its drawing (the markers node):
    publishing serialises and copies at once, so the next drawing may reuse the objects."""
    points = _actuator_marker_points(cap_outlines_mm, tip_mm, targets_mm, (), tip_path_points)
    for marker, drawn in zip(message.markers, points):
        marker.header, marker.points = header(t_s, frame_id), drawn
    return message


def _actuator_marker_points(cap_outlines_mm, tip_mm, targets_mm, tip_path_mm,
                            tip_path_points) -> tuple[list, list, list, list]:
    """The point lists of the four markers of ACTUATOR_MARKERS."""
    if isinstance(cap_outlines_mm, np.ndarray) and cap_outlines_mm.ndim == 3:   # all at once
        every = points_m(cap_outlines_mm)
        k = cap_outlines_mm.shape[1]
        caps = [every[i:i + k] for i in range(0, len(every), k)]
    else:
        caps = [points_m(outline) for outline in cap_outlines_mm]
    segments = []
    for corners in caps:        # a corner ends one side and starts the next: one message
        for a, b in zip(corners, corners[1:] + corners[:1]):   # each side, the last closing it
            segments += [a, b]
    path = list(tip_path_points) if tip_path_points is not None else [point_m(p) for p in tip_path_mm]
    return segments, [point_m(tip_mm)], [point_m(t) for t in targets_mm], path
