"""QoS profiles of the stack's topics, with the ROS compatibility rule both runtimes follow.

- COMMANDS: reliable, volatile, depth 10 -- a lost pump command is a safety problem.
- EVENTS: reliable, volatile, depth 100 -- snap events must all arrive, in bursts too.
- LATCHED: reliable, transient-local, depth 1 -- state and plans: a late joiner gets the last.
- SENSOR_DATA: best effort, volatile, depth 5 -- rclpy's qos_profile_sensor_data; a newer
  sample beats a retransmitted old one.

`late_joiner_depth` (transient-local only): a publisher keeps this many for subscriptions that
join later, fewer than the `depth` a subscription queues. A status stream is read live in full
(depth 20, so a subscriber held up for a moment loses none of a quick succession) while a late
joiner -- `ros2 topic echo --once` -- gets the current status, not the oldest of twenty.
"""
from __future__ import annotations

from dataclasses import dataclass

from rosbags.interfaces import (Qos as BagQos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)

RELIABILITIES = ("reliable", "best_effort")
DURABILITIES = ("volatile", "transient_local")


@dataclass(frozen=True)
class Qos:
    reliability: str = "reliable"
    durability: str = "volatile"
    depth: int = 10
    late_joiner_depth: int | None = None     # None: depth

    def __post_init__(self):
        if self.reliability not in RELIABILITIES:
            raise ValueError(f"reliability must be one of {RELIABILITIES}, got {self.reliability!r}")
        if self.durability not in DURABILITIES:
            raise ValueError(f"durability must be one of {DURABILITIES}, got {self.durability!r}")
        if self.depth < 1:
            raise ValueError(f"depth must be >= 1, got {self.depth}")
        if self.late_joiner_depth is not None and not 1 <= self.late_joiner_depth <= self.depth:
            raise ValueError(f"late_joiner_depth must lie in [1, depth], got {self.late_joiner_depth}")

    @property
    def publisher_depth(self) -> int:
        """What a publisher keeps: what it hands a late joiner of a transient-local topic."""
        return self.depth if self.late_joiner_depth is None else self.late_joiner_depth

    def accepts(self, offered: "Qos") -> str | None:
        """Why a subscription with this (requested) QoS gets nothing from `offered`, or None.

        ROS's request-vs-offer rule: a reliable request needs a reliable offer, a
        transient-local request needs a transient-local offer."""
        if self.reliability == "reliable" and offered.reliability == "best_effort":
            return "the subscription requests reliable delivery, the publisher offers best effort"
        if self.durability == "transient_local" and offered.durability == "volatile":
            return "the subscription requests transient-local durability, the publisher offers volatile"
        return None

    def to_bag(self) -> BagQos:
        """The rosbag2 metadata form (offered_qos_profiles)."""
        zero = QosTime(0, 0)
        # rosbag2 writes "infinite" durations as its max values; 0 means "default" to it too.
        return BagQos(QosHistory.KEEP_LAST, self.depth,
                      QosReliability[self.reliability.upper()],
                      QosDurability[self.durability.upper()], zero, zero,
                      QosLiveliness.AUTOMATIC, zero, False)

    @classmethod
    def from_bag(cls, qos: BagQos) -> "Qos":
        reliability = "best_effort" if qos.reliability == QosReliability.BEST_EFFORT else "reliable"
        durability = "transient_local" if qos.durability == QosDurability.TRANSIENT_LOCAL else "volatile"
        return cls(reliability, durability, max(1, int(qos.depth)))


COMMANDS = Qos("reliable", "volatile", 10)
EVENTS = Qos("reliable", "volatile", 100)
LATCHED = Qos("reliable", "transient_local", 1)
SENSOR_DATA = Qos("best_effort", "volatile", 5)
