"""The one progress display of `muaori run`: a share of a known total, on a named clock.

The total is what will end the run, known before it starts -- the planner's prediction for
the whole tour (simulated seconds on a simulated scene, wall seconds on hardware), the
sweep's planned volume, else the scene's length -- and the display shows the share of it
done, never past 100 % until the run has ended, with the wall-clock time so far and the
wall-clock time left (ETA). The planner's total moves as legs finish (a finished leg counts
with the time it took), so the share, not a changing denominator, is what is shown.

On a terminal a tqdm bar redraws in place on stderr; in a pipe or a log, where a redrawn bar
is a stream of carriage returns, one line every `every_s` seconds of wall time (and at the
end) says the same. tqdm: a small library with no dependencies of its own, the bar that
scientific Python tools use; rich draws more but would pull a console layer into every run.
"""
from __future__ import annotations

import sys
import time
from typing import Callable, TextIO

# Just short of the end: what a run that has not ended can show at most.
NOT_DONE = 99.0


class ProgressDisplay:
    """Percent done of one total, on a terminal as a bar, elsewhere as a line every few
    seconds. `describe(done, total)` words the counted quantity on its clock ("288 of 457
    simulated s of the plan"); update(share) takes the share done (0..1)."""

    def __init__(self, title: str, *, stream: TextIO | None = None, every_s: float = 5.0,
                 clock: Callable[[], float] = time.monotonic, terminal: bool | None = None):
        self.title, self.every_s, self.clock = title, every_s, clock
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", lambda: False)
        self.terminal = isatty() if terminal is None else terminal
        self.start: float | None = None     # the first update starts it (the run has begun)
        self.percent = 0.0
        self.detail = ""
        self._last_line: float | None = None
        self._bar = None

    def _begin(self) -> None:
        self.start = self.clock()
        if self.terminal:
            from tqdm import tqdm
            self._bar = tqdm(total=100.0, desc=self.title, file=self.stream, unit="%",
                             bar_format="{desc}: {percentage:3.0f}%|{bar}| "
                                        "[{elapsed}<{remaining} wall{postfix}]",
                             dynamic_ncols=True, leave=True, mininterval=0.2)

    def update(self, share: float, detail: str = "") -> None:
        """The run is `share` of the way (clamped to 0 .. NOT_DONE %); `detail` says of what.
        The first update shows the display: a run that never started shows none."""
        if self.start is None:
            self._begin()
        percent = min(max(100.0 * share, 0.0), NOT_DONE) if share == share else 0.0
        self.percent = max(self.percent, percent)        # a total that grows never goes back
        self.detail = detail
        if self._bar is not None:
            self._bar.set_postfix_str(detail, refresh=False)
            self._bar.update(self.percent - self._bar.n)
            return
        now = self.clock()
        if self._last_line is None or now - self._last_line >= self.every_s:
            self._line(now)

    def close(self, finished: bool) -> None:
        """The run ended: 100 % if it finished what it set out to do, else where it stopped
        (nothing if it never started: a scene that fails to load has only its error)."""
        if self.start is None:
            return
        if finished:
            self.percent = 100.0
        if self._bar is not None:
            self._bar.set_postfix_str(self.detail, refresh=False)
            self._bar.update(self.percent - self._bar.n)
            self._bar.close()
        else:
            self._line(self.clock())

    def _line(self, now: float) -> None:
        self._last_line = now
        wall = now - self.start
        eta = (f", about {_duration(wall * (100.0 - self.percent) / self.percent)} wall left"
               if 0 < self.percent < 100 else "")
        detail = f": {self.detail}" if self.detail else ""
        print(f"{self.title}: {int(self.percent):3d}%{detail}; {_duration(wall)} wall{eta}",
              file=self.stream, flush=True)


def _duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 60:
        return f"{seconds:.0f} s"
    minutes, rest = divmod(int(round(seconds)), 60)
    return f"{minutes} min {rest:02d} s" if minutes < 60 else f"{minutes // 60} h {minutes % 60:02d} min"
