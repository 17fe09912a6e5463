"""The newest message of a topic, turned into its reading only when a node asks for it.

A node that keeps the latest belief or pump status for a later decision (the planner plans
from it now and then, the markers draw it twice a second) need not read every message of a
topic that comes ten or twenty times a second: `take` keeps the message, `value` reads it
once, the first time it is asked for after a new one came.
"""
from __future__ import annotations

from typing import Any, Callable, Generic, TypeVar

Reading = TypeVar("Reading")


class Latest(Generic[Reading]):
    def __init__(self, read: Callable[[Any], Reading]):
        self._read = read
        self._message: Any = None
        self._value: Reading | None = None

    def take(self, message: Any) -> None:
        self._message, self._value = message, None

    @property
    def value(self) -> Reading | None:
        """The newest message's reading (None before the first message)."""
        if self._value is None and self._message is not None:
            self._value = self._read(self._message)
        return self._value
