import math

import numpy as np
import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.pilot.expert import Expert, ExpertConfig, line_following_rate, line_target


def test_on_the_line_and_along_it_the_law_commands_nothing():
    assert line_following_rate(0.0, 0.0, 0.8, ExpertConfig()) == 0.0


@pytest.mark.parametrize("speed", [0.6, 0.8, 1.0])
def test_the_law_turns_back_towards_the_line(speed):
    cfg = ExpertConfig()
    assert line_following_rate(0.5, 0.0, speed, cfg) < 0  # left of the line: turn right
    assert line_following_rate(-0.5, 0.0, speed, cfg) > 0
    assert line_following_rate(0.0, math.radians(30), speed, cfg) < 0  # nose left: turn right


def test_the_lookahead_scales_with_the_speed():
    # The same offset in seconds of flight (e / v) gives the same command at every speed.
    cfg = ExpertConfig()
    assert line_following_rate(0.3, 0.1, 0.6, cfg) == pytest.approx(line_following_rate(0.5, 0.1, 1.0, cfg))
    # Below min_speed the lookahead stays put (a hover has no course).
    assert line_following_rate(0.3, 0.0, 0.0, cfg) == pytest.approx(line_following_rate(0.3, 0.0, 0.3, cfg))


def test_the_law_is_the_damped_second_order_it_says():
    # Linearised: r = -(k/(vT))·e - k·psi, so omega² = k/T and 2·zeta·omega = k.
    cfg = ExpertConfig()
    v, e, psi = 0.8, 1e-4, 1e-4
    de = line_following_rate(e, 0.0, v, cfg) / e * v  # -omega²
    dpsi = line_following_rate(0.0, psi, v, cfg) / psi  # -2·zeta·omega
    omega = math.sqrt(-de)
    zeta = -dpsi / (2 * omega)
    assert omega == pytest.approx(math.sqrt(cfg.heading_gain / cfg.lookahead_time), rel=1e-3)
    assert zeta == pytest.approx(0.5 * math.sqrt(cfg.heading_gain * cfg.lookahead_time), rel=1e-3)
    assert 0.7 <= zeta <= 1.1  # damped, not sluggish


def test_far_off_the_line_the_intercept_is_limited():
    cfg = ExpertConfig()
    far = line_following_rate(50.0, -cfg.max_intercept, 0.6, cfg)
    assert far == pytest.approx(0.0, abs=1e-9)  # already at the largest intercept: hold it


def test_the_line_weights_the_nearest_stations_most():
    targets = np.array([[1.0, 0.5], [2.0, 0.0], [4.0, 0.0]])
    y = line_target(targets, 0.0)
    assert y == pytest.approx(0.5 / (1 + 1 / 4 + 1 / 16))


def test_the_expert_is_smoothed_and_clipped():
    cfg = ExpertConfig(smoothing=0.1)
    expert = Expert(cfg, 1 / 30)
    args = (np.array([0.0, 2.0, 1.8]), np.array([0.6, 0.0, 0.0]), 0.0, np.zeros((0, 4)), 0.0, 3.05, 0.3)
    first = expert.act(*args)
    assert -1.0 < first < 0.0
    for _ in range(60):
        last = expert.act(*args)
    assert last == pytest.approx(-1.0)  # 2 m off: full right
    expert.reset()
    assert expert.command == 0.0


@pytest.mark.parametrize("bad", [{"heading_gain": 0.0}, {"lookahead_time": -1.0}, {"max_intercept": 2.0},
                                 {"smoothing": -0.1}, {"lookahead": ()}])
def test_bad_settings_are_refused_by_name(bad):
    name = next(iter(bad))
    with pytest.raises(OrchardNavError, match=name):
        ExpertConfig(**bad)
