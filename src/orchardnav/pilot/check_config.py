"""What the expert's step-response check flies and the numbers it must meet (`pilot.check`).

Kept apart from the flights so that the CLI's flags are read without loading MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from orchardnav.errors import OrchardNavError

CASES = ("heading", "lateral")
"""The two steps: a heading step (error in degrees) and a lateral step (error in m)."""


@dataclass(frozen=True)
class Requirements:
    """What a well-damped pilot must show, the worst case over speeds and seeds."""

    max_heading_overshoot_deg: float = 10.0
    """Heading overshoot past the row's direction after the heading step, degrees."""
    max_lateral_overshoot: float = 0.15
    """Overshoot past the lane's centre line after the lateral step, m."""
    max_settling_s: float = 3.0
    """Settling time of either step into its band, s."""
    max_hover_drift: float = 0.02
    """Horizontal drift in a hover with zero command, m/s."""


@dataclass(frozen=True)
class StepCheckConfig:
    """How the step responses are flown and judged."""

    speeds: tuple[float, ...] = (0.6, 0.8, 1.0)
    """Forward-speed setpoints flown, m/s."""
    n_seeds: int = 3
    """Flights of each step at each speed (and hovers), seeded from the first seed on."""
    gusts: bool = True
    """Fly in the flights' disturbances (gusts, imbalance, state noise); off: still air."""
    heading_step_deg: float = 30.0
    """Heading step, degrees (positive: the nose turned left)."""
    lateral_step: float = 0.5
    """Lateral step, m (positive: moved left of the centre line)."""
    heading_band_deg: float = 3.0
    """The heading has settled inside ± this, degrees."""
    lateral_band: float = 0.05
    """The lateral offset has settled inside ± this, m."""
    lead_s: float = 4.0
    """Straight flight before the step, s."""
    window_s: float = 10.0
    """Flight after the step over which the response is measured, s."""
    hover_s: float = 20.0
    """Length of each hover, s (after 2 s of settling)."""
    preset: str = "mixed"
    """Whose lane (row spacing) is flown, trees left out."""
    required: Requirements = field(default_factory=Requirements)
    """The numbers the check must meet."""

    def __post_init__(self) -> None:
        if not self.speeds or min(self.speeds) <= 0:
            raise OrchardNavError(f"check speeds must be positive m/s, got {self.speeds}")
        if self.n_seeds < 1:
            raise OrchardNavError(f"check seeds: at least 1, got {self.n_seeds}")
        for name in ("heading_band_deg", "lateral_band", "lead_s", "window_s", "hover_s"):
            if getattr(self, name) <= 0:
                raise OrchardNavError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.heading_step_deg == 0 and self.lateral_step == 0:
            raise OrchardNavError("heading_step_deg and lateral_step are both 0: nothing to measure")
