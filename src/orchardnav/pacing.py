"""`Pacer`: keeps a loop on the wall clock's schedule.

Everything that runs in real time paces itself with it: the onboard loop (`deploy.onboard`), the
simulator served as a MAVLink vehicle (`deploy.vehicle`) and a person flying the simulator
(`teleop.session`, whose `TickClock` adds the real-time factor on top).
"""

from __future__ import annotations

import time
from collections.abc import Callable


class Pacer:
    """Tick k after a (re)start is due at start + k·period, on ``clock``, s.

    `wait` sleeps until the next tick is due. A late loop does not sleep, so it runs back to back
    until it is on schedule again, unless it is more than ``max_lag_s`` behind: then the schedule
    restarts from now (the lost time is not made up in a burst).

    Args:
        period: time between ticks, s (> 0).
        max_lag_s: how far behind the schedule may fall before it restarts, s.
        clock: the wall clock, s (``time.monotonic``).
        sleep: how to wait, s (``time.sleep``).
    """

    def __init__(self, period: float, max_lag_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if not period > 0:
            raise ValueError(f"period must be > 0 s, got {period}")
        self.period, self.max_lag_s = period, max_lag_s
        self._clock, self._sleep = clock, sleep
        self.due = clock()
        """When the next tick is due, s on ``clock``."""

    def restart(self) -> None:
        """The next tick is due now."""
        self.due = self._clock()

    def advance(self) -> None:
        """One tick was run: the next is due one period after this one was."""
        self.due += self.period

    def late(self) -> bool:
        """The next tick is already due."""
        return self._clock() > self.due

    def wait(self) -> None:
        """Until the next tick is due: at once when late, restarting the schedule when more than
        ``max_lag_s`` behind."""
        now = self._clock()
        if self.due > now:
            self._sleep(self.due - now)
        elif now - self.due > self.max_lag_s:
            self.due = now

    def tick(self) -> None:
        """`advance`, then `wait`: the end of one pass of a loop that runs every ``period``."""
        self.advance()
        self.wait()
