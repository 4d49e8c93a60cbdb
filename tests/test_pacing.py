"""`orchardnav.pacing`: a pacer sleeps the rest of each period, runs a late loop back to back,
and restarts its schedule once it is more than its lag behind."""

import pytest

from orchardnav.pacing import Pacer


class FakeWall:
    """A wall clock that moves only when slept on or when told (s)."""

    def __init__(self) -> None:
        self.now, self.slept = 0.0, []

    def clock(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now += s


def test_a_pacer_sleeps_the_rest_of_each_period_on_schedule():
    wall = FakeWall()
    pacer = Pacer(0.1, clock=wall.clock, sleep=wall.sleep)
    for _ in range(5):
        wall.now += 0.03  # the loop's work
        pacer.tick()
    assert wall.slept == pytest.approx([0.07] * 5) and wall.now == pytest.approx(0.5)


def test_a_late_pacer_runs_back_to_back_then_restarts_past_its_lag():
    wall = FakeWall()
    pacer = Pacer(0.1, max_lag_s=0.25, clock=wall.clock, sleep=wall.sleep)
    wall.now += 0.15
    pacer.advance()
    assert pacer.late()
    pacer.wait()  # 0.05 s behind: no sleep, the schedule keeps its place
    assert not wall.slept and pacer.due == pytest.approx(0.1)
    wall.now += 0.4  # now 0.45 s behind the next tick due at 0.2 s
    pacer.tick()
    assert not wall.slept and pacer.due == pytest.approx(wall.now)  # restarted from now
    pacer.tick()
    assert wall.slept == pytest.approx([0.1])


def test_a_pacer_refuses_a_period_that_is_not_positive():
    with pytest.raises(ValueError, match="period"):
        Pacer(0.0)
