"""Named variants of the simulated pilot, for studying the loop against the pilot it has.

The paper's discussion worries that a person at the sticks reacts late, or gets inconsistent
over a sitting as the agent improves. Each variant changes only the watching pilot
(`InterventionConfig`); its steering (the expert) stays the same, so a difference in the loop's
results is the watching alone. Every variant is seeded like the default pilot.

* ``default``: the pilot of every simulated flight (`InterventionConfig` defaults).
* ``late``: reaction delay 0.9 ± 0.25 s instead of 0.35 ± 0.1 s: notices the same dangers, later.
* ``inconsistent``: every threshold drifts by ``exp(d)``, ``d`` a random walk with a 25 % spread
  and a 60 s memory, drawn afresh each flight: warier at times, laxer at others.
"""

from __future__ import annotations

import dataclasses

from orchardnav.errors import OrchardNavError
from orchardnav.pilot.shared_control import PilotConfig

LATE_REACTION = (0.9, 0.25)
"""The late pilot's reaction delay, mean and standard deviation, s."""
INCONSISTENT_DRIFT = 0.25
"""The inconsistent pilot's threshold drift, stationary standard deviation of the log factor."""
INCONSISTENT_MEMORY_S = 60.0
"""…and its correlation time, s."""

PILOT_MODELS: dict[str, str] = {
    "default": "the simulated pilot of every flight",
    "late": f"reacts after {LATE_REACTION[0]:g} ± {LATE_REACTION[1]:g} s instead of 0.35 ± 0.1 s",
    "inconsistent": f"thresholds drift ±{100 * INCONSISTENT_DRIFT:.0f} % with a "
                    f"{INCONSISTENT_MEMORY_S:g} s memory",
}
"""The variants by name, with what each changes."""


def pilot_model(name: str, base: PilotConfig | None = None) -> PilotConfig:
    """``base`` (default: `PilotConfig()`) as the pilot variant ``name`` (`PILOT_MODELS`)."""
    base = base or PilotConfig()
    watch = base.intervention
    if name == "default":
        return base
    if name == "late":
        watch = dataclasses.replace(watch, reaction_delay=LATE_REACTION)
    elif name == "inconsistent":
        watch = dataclasses.replace(watch, threshold_drift=INCONSISTENT_DRIFT,
                                    drift_time_constant=INCONSISTENT_MEMORY_S)
    else:
        raise OrchardNavError(f"unknown pilot {name!r}; expected one of {', '.join(PILOT_MODELS)}")
    return dataclasses.replace(base, intervention=watch)
