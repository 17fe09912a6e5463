"""State diagram of an actuator (docs/model.md, section 4), derived from thresholds, never tabulated.

Groups are the distinct panel depths in a design, in increasing Delta; the actuator state is
an integer whose bit i is group i's panel (1 = popped out). A monotone rise from a state
snaps out the unset groups with the lowest `p+` (several at once only if their thresholds
are equal); a monotone fall snaps in the set groups with the highest `p-`. So each state has
at most one rising and one falling single-threshold transition.

Not every state can occur. Each group is a hysteron (out above `p+`, in below `p-`), and from
rest the states that a pressure history can leave are exactly those in which no group is out
while a group that snaps out no later and snaps in no earlier is in: with `p+_i >= p+_j` and
`p-_i >= p-_j`, a rise that snaps i out has passed j's `p+`, and a fall that snaps j in has
passed i's `p-` first. When the thresholds are nested (a larger `p+` goes with a more
negative `p-`, as in the paper's library) no such pair exists, all `2^g` states occur and
there are `2^(g+1) - 2` transitions. Otherwise `transitions` and `configurations()` list only
what can occur from rest, `reachable_states` the states, and `unreachable_reason` says why a
state cannot occur.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property

from ..errors import StateError
from .design import Design
from .library import ModuleLibrary, Threshold


@dataclass(frozen=True)
class Group:
    delta_mm: int
    p_plus: Threshold
    p_minus: Threshold


@dataclass(frozen=True)
class Transition:
    source: int
    target: int
    threshold_kpa: float
    direction: str              # "+" snap out on a rise, "-" snap in on a fall
    groups: tuple[int, ...]     # group indices that snap


@dataclass(frozen=True)
class ConfigurationPoint:
    """A configuration the paper uses: a stable state at p = 0, or either side of a snap."""

    state: int
    kind: str                   # "stable", "before" or "after"
    pressure_kpa: float
    transition: Transition | None = None


_LABEL_RE = re.compile(r"^s\^\{([01]*)\}$")


class StateDiagram:
    def __init__(self, groups: tuple[Group, ...]):
        self.groups = tuple(groups)
        for group in self.groups:
            if not group.p_minus.mean_kpa < 0.0 < group.p_plus.mean_kpa:
                raise StateError(f"group Delta = {group.delta_mm} mm: need p- < 0 < p+")

    @classmethod
    def for_design(cls, design: Design, library: ModuleLibrary) -> "StateDiagram":
        groups = []
        for delta in design.deltas_mm:
            module_type = library.module_type(delta)
            groups.append(Group(delta, module_type.p_plus, module_type.p_minus))
        return cls(tuple(groups))

    @property
    def n_states(self) -> int:
        return 1 << len(self.groups)

    @property
    def states(self) -> range:
        return range(self.n_states)

    def check_state(self, state: int) -> None:
        if not 0 <= state < self.n_states:
            raise StateError(f"state {state} does not exist: this design has {self.n_states} states")

    # -- labels: bits in order of increasing Delta, as the paper writes s^{01} -------------
    def label(self, state: int) -> str:
        self.check_state(state)
        return self._labels[state]

    @cached_property
    def _labels(self) -> tuple[str, ...]:
        """Every state's label, once (a state message carries one ten times a second)."""
        return tuple("s^{" + "".join(str((state >> i) & 1) for i in range(len(self.groups))) + "}"
                     for state in range(self.n_states))

    def parse_state(self, text: str) -> int:
        """A state from its label `s^{01}` or its bits `01` (group order: increasing Delta)."""
        text = text.strip()
        match = _LABEL_RE.match(text)
        bits = match.group(1) if match else text
        if set(bits) - {"0", "1"} or len(bits) != len(self.groups):
            raise StateError(f"state {text!r}: expected {len(self.groups)} bits such as "
                             f"{self.label(self.n_states - 1)!r} (one per group, Delta "
                             + ", ".join(str(g.delta_mm) for g in self.groups) + " mm)")
        return sum(int(b) << i for i, b in enumerate(bits))

    # -- stability and transitions ----------------------------------------------------------
    def stable_interval(self, state: int) -> tuple[float, float]:
        """Open pressure interval (kPa) over which `state` is kept (nominal thresholds)."""
        self.check_state(state)
        low = max((g.p_minus.mean_kpa for i, g in enumerate(self.groups) if state >> i & 1),
                  default=float("-inf"))
        high = min((g.p_plus.mean_kpa for i, g in enumerate(self.groups) if not state >> i & 1),
                   default=float("inf"))
        return low, high

    def rise(self, state: int) -> Transition | None:
        unset = [i for i in range(len(self.groups)) if not state >> i & 1]
        if not unset:
            return None
        threshold = min(self.groups[i].p_plus.mean_kpa for i in unset)
        snapping = tuple(i for i in unset if self.groups[i].p_plus.mean_kpa == threshold)
        return Transition(state, state | sum(1 << i for i in snapping), threshold, "+", snapping)

    def fall(self, state: int) -> Transition | None:
        set_ = [i for i in range(len(self.groups)) if state >> i & 1]
        if not set_:
            return None
        threshold = max(self.groups[i].p_minus.mean_kpa for i in set_)
        snapping = tuple(i for i in set_ if self.groups[i].p_minus.mean_kpa == threshold)
        return Transition(state, state & ~sum(1 << i for i in snapping), threshold, "-", snapping)

    @cached_property
    def reachable_states(self) -> tuple[int, ...]:
        """The states a pressure history from rest (all panels in, 0 kPa) can leave."""
        return tuple(sorted(self.reachable_from(0)))

    def is_reachable(self, state: int) -> bool:
        self.check_state(state)
        return state in self.reachable_states

    def unreachable_reason(self, state: int) -> str | None:
        """Why `state` cannot occur from rest (None if it can), in words that tell it apart
        from every other state: each group's panel in the state, then each group that is out
        while groups that snap out no later and back in no earlier are in."""
        if self.is_reachable(state):
            return None
        groups = self.groups

        def name(i: int) -> str:
            return f"Delta {groups[i].delta_mm} mm"

        def listed(items: list[str]) -> str:
            return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]

        panels = ", ".join(f"{name(i)} {'out' if state >> i & 1 else 'in'}"
                           for i in range(len(groups)))
        clauses = []
        for i, out in enumerate(groups):
            if not state >> i & 1:
                continue
            blocking = [j for j, inside in enumerate(groups)
                        if j != i and not state >> j & 1
                        and out.p_plus.mean_kpa >= inside.p_plus.mean_kpa
                        and out.p_minus.mean_kpa >= inside.p_minus.mean_kpa]
            if not blocking:
                continue
            one = len(blocking) == 1
            them = listed([name(j) for j in blocking])
            plus = listed([f"{groups[j].p_plus.mean_kpa:g}" for j in blocking])
            minus = listed([f"{groups[j].p_minus.mean_kpa:g}" for j in blocking])
            clauses.append(
                f"{name(i)} cannot be out while {them} {'is' if one else 'are'} in: it snaps "
                f"out at {out.p_plus.mean_kpa:g} kPa, not below {'its' if one else 'their'} "
                f"p+ of {plus} kPa, and back in at {out.p_minus.mean_kpa:g} kPa, not below "
                f"{'its' if one else 'their'} p- of {minus} kPa; so a rise that snaps "
                f"{name(i)} out snaps {them} out too, and a fall that snaps "
                f"{them if one else 'any of them'} in snaps {name(i)} in first")
        if not clauses:
            return f"{self.label(state)} ({panels}) cannot occur: no pressure history from rest leaves it"
        return f"{self.label(state)} ({panels}) cannot occur: " + "; and ".join(clauses)

    @cached_property
    def transitions(self) -> tuple[Transition, ...]:
        """The transitions that can occur: out of every state reachable from rest."""
        found = []
        for state in self.reachable_states:
            for transition in (self.rise(state), self.fall(state)):
                if transition is not None:
                    found.append(transition)
        return tuple(found)

    def reachable_from(self, state: int) -> set[int]:
        seen, frontier = {state}, [state]
        while frontier:
            current = frontier.pop()
            for transition in (self.rise(current), self.fall(current)):
                if transition is not None and transition.target not in seen:
                    seen.add(transition.target)
                    frontier.append(transition.target)
        return seen

    def configurations(self) -> tuple[ConfigurationPoint, ...]:
        """Stable states at p = 0, then each transition just before and just after its snap
        (only states and transitions that can occur from rest)."""
        points = [ConfigurationPoint(s, "stable", 0.0) for s in self.reachable_states]
        for transition in self.transitions:
            points.append(ConfigurationPoint(transition.source, "before",
                                             transition.threshold_kpa, transition))
            points.append(ConfigurationPoint(transition.target, "after",
                                             transition.threshold_kpa, transition))
        return tuple(points)
