"""Snaps of under two counts on a coarse ADC: a count crossed against the sweep, away from
where the readings flicker.

On an ADC whose step is far above the noise (an 8-bit converter over +-100 kPa: 1 kPa a
count, noise a few hundredths) the readings form a staircase: the pressure is known only to
a count, and window means see a snap of one count no better than the line crossing a count.
But the volume keeps moving on a fine grid, and the staircase has a shape a snap breaks:

- the reading crosses a count boundary in the sweep's direction once per `dwell` of volume
  (a count over dp/dV), flickering between the two counts only while the pressure is within
  the noise of the boundary -- a zone a few noise widths wide, a small part of a dwell;
- between those zones the reading holds still. A count crossed *against* the sweep (down
  while inflating, up while deflating) well past the last zone, and held, is the pressure
  jumping against the sweep: a snap.
- A snap that crosses no boundary leaves no mark in time, only a dwell longer than the ones
  before it by its step over dp/dV. That is reported too, as a snap somewhere in the dwell
  (`untimed`): the belief needs it (the state is wrong without it), but its time is only
  known to the dwell, seconds.

The tracker is streaming and works on the sensor's raw readings (the grid is theirs). It
also carries the staircase's own pressure at any volume: the last crossing's boundary plus
dp/dV (one count over the dwell) times the volume since -- far finer than a count, so the
snap's threshold comes from it rather than from a reading rounded to a count.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from statistics import median

# A reading against the sweep is a flicker while it lies within this many flicker-zone
# widths (the widest of the latest zones) of the zone's first sample, and at least
# ZONE_MIN_DWELL of a dwell.
ZONE_WIDTHS = 2.0
ZONE_MIN_DWELL = 0.2
# Readings against the sweep, at one count, a snap must show within HOLD_WINDOW samples of
# its first (it holds for a good part of a dwell; where it lands near a boundary the
# readings flicker there too).
HOLD_SAMPLES = 3
HOLD_WINDOW = 5
# A dwell this much longer than the ones before it holds a snap that crossed no boundary
# (measured: dwells of one sweep agree to +-7 %; a third of a count is far outside that).
UNTIMED_DWELL_RATIO = 1.3
# Dwells (volume between consecutive crossings) that must agree, within DWELL_AGREEMENT of
# each other, before the staircase is trusted: the first crossings of a sweep come fast,
# while the tube's offset settles after a start or reversal.
MIN_CROSSINGS = 2
DWELL_AGREEMENT = 1.3
# ... and the flicker zones must be this narrow against a dwell: where the noise is a good
# part of a count (a 10-bit converter, 0.05 kPa of noise on 0.25 kPa counts) the zones run
# into each other and there is no staircase to read; the window tests see those steps.
MAX_ZONE_DWELL = 0.3


@dataclass(frozen=True)
class StaircaseSnap:
    position: int          # sweep position of the first reading against the sweep
    counts: int            # counts crossed against the sweep (0: none, an untimed snap)
    step_kpa: float        # size of the step (> 0): the counts crossed, or the dwell's excess
    pressure_kpa: float    # the staircase's pressure at the snap (raw sensor scale)
    slope_kpa_per_ml: float
    # How far past the flicker zone the pressure was, in noise widths (the zone spans about
    # six): the evidence that this was no flicker.
    z: float
    # Sweep position of the crossing before the snap where it crossed no boundary: the snap
    # lies somewhere in [untimed_from, position]; None for a snap seen when it happened.
    untimed_from: int | None = None


@dataclass
class _Crossing:
    boundary_kpa: float    # pressure midway between the two counts
    first_new_ml: float    # volume of the first reading at the new count
    last_old_ml: float     # volume of the last flicker back to the old count
    position: int          # sweep position of the first reading at the new count
    # (position, volume) of the first reading of the latest unbroken run back at the old count
    back_run: tuple[int, float] | None = None
    last_back_ml: float | None = None   # volume of the last reading back at the old count at all

    @property
    def centre_ml(self) -> float:
        return 0.5 * (self.first_new_ml + self.last_old_ml)


class StaircaseTracker:
    """One sweep's staircase; see the module docstring. `direction` +1 inflating, -1 deflating."""

    def __init__(self, lsb_kpa: float, direction: int):
        self.lsb = lsb_kpa
        self.direction = direction
        self._level: int | None = None        # count the readings hold
        self._crossing: _Crossing | None = None
        self._last_centre: float | None = None
        self._dwells: deque[float] = deque(maxlen=6)     # volume between crossings (signed)
        self._widths: deque[float] = deque(maxlen=4)     # flicker zones' extent in volume
        self._against: list[tuple[int, int, float]] = []   # readings since the first against
        self._quiet_until = -math.inf                    # readings only followed till then
        self._grid_offset = 0.0
        self._last_reading = math.nan
        self._holding_level = False     # the latest reading was at the level, none held against
        self._dwell: tuple[float | None, float | None] = (None, None)   # see _learn

    def _count(self, pressure_kpa: float) -> int:
        return round(pressure_kpa / self.lsb)

    @property
    def dwell_ml(self) -> float | None:
        """Volume per count (its sign the sweep's), from the latest crossings; None until
        they agree, and while the flicker zones are too wide to tell a snap from them."""
        return self._dwell[1]

    def _agreed_dwell(self) -> float | None:
        return self._dwell[0]

    def _learn(self) -> None:
        """(dwell to read pressures by, dwell fit for detection) from the latest dwells and
        zones: they change only at a crossing, and are read at most readings. Detection asks
        that no recent zone be wide; reading a pressure, that the zones are narrow as a rule
        (one wide zone blurs one crossing's volume by far less than a count)."""
        dwell = self._dwell_from_crossings()
        if dwell is None or not self._widths:
            self._dwell = (None, None)
            return
        limit = MAX_ZONE_DWELL * abs(dwell)
        self._dwell = (dwell if median(self._widths) <= limit else None,
                       dwell if max(self._widths) <= limit else None)

    def _dwell_from_crossings(self) -> float | None:
        if len(self._dwells) < MIN_CROSSINGS:
            return None
        latest = [abs(d) for d in list(self._dwells)[-MIN_CROSSINGS:]]
        if max(latest) > DWELL_AGREEMENT * min(latest) or min(latest) == 0:
            return None
        return median(list(self._dwells)[-MIN_CROSSINGS:])

    def pressure_at(self, volume_ml: float, for_detection: bool = True) -> float | None:
        """The staircase's pressure at a volume of this segment (raw sensor scale); None
        where the staircase cannot be read (see _learn)."""
        dwell = self.dwell_ml if for_detection else self._agreed_dwell()
        if dwell is None or self._crossing is None or dwell * self.direction <= 0:
            return None
        return self._crossing.boundary_kpa + self.lsb * self.direction * \
            (volume_ml - self._crossing.centre_ml) / dwell

    def pressure_before(self, position: int, volume_ml: float) -> float | None:
        """The staircase's pressure at a snap found otherwise (first sample after it at
        `position`), where the crossing it is read from came before the snap."""
        if self._crossing is None or self._crossing.position >= position:
            return None
        return self.pressure_at(volume_ml, for_detection=False)

    def push(self, position: int, t_s: float, volume_ml: float,
             pressure_kpa: float) -> StaircaseSnap | None:
        if pressure_kpa == self._last_reading and self._holding_level:
            return None      # most readings: the count held, nothing to learn
        d = self.direction
        count = self._count(pressure_kpa)
        self._last_reading = pressure_kpa
        self._holding_level = False
        # The converter's grid need not hold 0: its offset, for the boundaries' pressures.
        self._grid_offset = pressure_kpa - count * self.lsb
        if self._level is None or t_s < self._quiet_until:
            self._level = count
            return None
        level = self._level
        if self._against:
            return self._hold(position, count, volume_ml)
        if (count - level) * d > 0:
            # Onward: a new count.
            if count == level + d:
                return self._start_crossing(count, position, volume_ml)
            else:                       # more than a count at once: no clean zone to learn
                self._level, self._crossing = count, None
            return None
        crossing = self._crossing
        if count == level:
            if crossing is not None:
                crossing.back_run = None
            self._holding_level = True
            return None
        # Against the sweep.
        if crossing is not None and count == level - d:
            crossing.last_back_ml = volume_ml
            if crossing.back_run is None:
                crossing.back_run = (position, volume_ml)
            if self._in_zone(volume_ml, crossing):
                crossing.last_old_ml = volume_ml      # a flicker: the zone reaches this far
                return None
        if crossing is None or self.dwell_ml is None:
            return None                           # nothing to tell a snap by yet
        self._against = [(position, count, volume_ml)]
        return None

    def _hold(self, position: int, count: int, volume_ml: float) -> StaircaseSnap | None:
        """A reading after one against the sweep: does the move hold?"""
        self._against.append((position, count, volume_ml))
        first, moved, first_volume = self._against[0]
        if sum(c == moved for _, c, _ in self._against) >= HOLD_SAMPLES:
            crossing, dwell = self._crossing, self.dwell_ml
            slope = self.lsb / abs(dwell)
            width = max(max(self._widths), 1e-9) if self._widths else abs(dwell)
            z = 6.0 * (first_volume - crossing.first_new_ml) * self.direction / width
            counts = abs(moved - self._level)
            pressure = self.pressure_at(first_volume)
            if counts == 1 and crossing.back_run is not None and crossing.back_run[0] < first:
                # The readings went back to the old count inside the flicker zone and stayed:
                # the snap came while the pressure sat at the boundary, where the new count's
                # readings stopped.
                first, first_volume = crossing.back_run
                pressure = crossing.boundary_kpa
            snap = StaircaseSnap(first, counts, counts * self.lsb, pressure, slope, z)
            self.restart(moved)
            return snap
        if len(self._against) >= HOLD_WINDOW:
            # It did not hold: a reading out of place, not a snap; the rest are read again.
            rest = self._against[1:]
            self._against = []
            for p, c, v in rest:
                self.push(p, math.inf, v, c * self.lsb + self._grid_offset)
        return None

    def restart(self, level: int | None = None, quiet_until_s: float = -math.inf) -> None:
        """After a snap: the staircase starts again at `level` (dp/dV carries over: the
        dwell, not the crossing the pressure was measured from). After a pump start,
        reversal or rate change the sensor's tube offset moves by R dq while the cavity's
        pressure does not; until `quiet_until_s` the readings are followed, not read."""
        self._level = level
        self._crossing = None
        self._last_centre = None
        self._against = []
        self._quiet_until = quiet_until_s
        self._holding_level = False

    def _in_zone(self, volume_ml: float, crossing: _Crossing) -> bool:
        """Is a reading back at the old count a flicker: within reach of the zone's start?"""
        dwell = self.dwell_ml
        reach = ZONE_WIDTHS * (max(self._widths) if self._widths else 0.0)
        if dwell is not None:
            reach = max(reach, ZONE_MIN_DWELL * abs(dwell))
        elif not self._widths:
            return True     # nothing learnt yet: every move back counts as a flicker
        return (volume_ml - crossing.first_new_ml) * self.direction <= reach

    def _start_crossing(self, count: int, position: int, volume_ml: float) -> StaircaseSnap | None:
        """A new count onward; a snap if the dwell that ends here is too long."""
        previous = self._crossing
        expected = self.dwell_ml
        untimed = None
        if previous is not None:
            # The zone's extent: to the last reading back at the old count, flicker or not,
            # so that noisy counts (zones running into each other) show as wide zones.
            end = previous.last_back_ml if previous.last_back_ml is not None else previous.last_old_ml
            self._widths.append(abs(end - previous.first_new_ml))
            # The dwell ending here runs from the previous crossing's zone to this reading.
            if expected is not None and (volume_ml - previous.centre_ml) / expected > UNTIMED_DWELL_RATIO:
                untimed = self._untimed(previous, position, volume_ml, expected)
            elif self._last_centre is not None:
                self._dwells.append(previous.centre_ml - self._last_centre)
            self._last_centre = None if untimed is not None else previous.centre_ml
        self._learn()
        boundary = (self._level + 0.5 * self.direction) * self.lsb + self._grid_offset
        self._crossing = _Crossing(boundary, volume_ml, volume_ml, position)
        self._level = count
        return untimed

    def _untimed(self, previous: _Crossing, position: int, volume_ml: float,
                 expected: float) -> StaircaseSnap:
        """A snap inside the dwell after `previous`: its step is the extra volume times dp/dV;
        the pressure before it is taken half-way through the rest of the count."""
        extra = (volume_ml - previous.centre_ml) / expected - 1.0      # in counts
        step = min(extra, 1.0) * self.lsb
        pressure = previous.boundary_kpa + self.direction * 0.5 * (self.lsb - step)
        width = max(max(self._widths), 1e-9) if self._widths else abs(expected)
        z = 6.0 * (extra * abs(expected)) / width
        return StaircaseSnap(position, 0, step, pressure, self.lsb / abs(expected), z,
                             untimed_from=previous.position)
