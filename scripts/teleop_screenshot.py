"""Render the `orchardnav sim fly` window headless, a few seconds into a row, as a PNG.

No trained run is needed: the policy is `ConstantController(0.0)` (it flies straight). Row 3 of
the mixed orchard in autumn; the keys are scripted: SPACE takes over at 3 s, Left is held from
4 s to 5.2 s, Right from 8.7 s; the window is saved at 9 s (the pilot flying, turning right).
The flight is paced in real time, as `sim fly` flies it.

    .venv/bin/python scripts/teleop_screenshot.py [OUT.png]   # default docs/images/teleop.png
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ["SDL_VIDEODRIVER"] = "dummy"  # before pygame initialises: no window is opened

from orchardnav.controller import ConstantController  # noqa: E402
from orchardnav.pilot.human import HumanPilot  # noqa: E402
from orchardnav.sim.env import OrchardRowEnv  # noqa: E402
from orchardnav.teleop.devices import KeyboardReader, require_pygame  # noqa: E402
from orchardnav.teleop.session import fly_row  # noqa: E402
from orchardnav.teleop.window import Window  # noqa: E402
from orchardnav.world.conditions import FlightConditions  # noqa: E402

SNAP_FRAME = 270
"""The frame (30 Hz) at whose start the window is saved: 9 s in."""


def main(out: Path) -> None:
    pg = require_pygame()
    keys = {90: (pg.KEYDOWN, pg.K_SPACE), 120: (pg.KEYDOWN, pg.K_LEFT), 156: (pg.KEYUP, pg.K_LEFT),
            261: (pg.KEYDOWN, pg.K_RIGHT)}
    window = Window()
    env = OrchardRowEnv(conditions=FlightConditions(row=3, season="autumn", time_of_day="afternoon"))

    def script(frame: int) -> None:
        if frame in keys:
            kind, key = keys[frame]
            pg.event.post(pg.event.Event(kind, key=key))
        if frame == SNAP_FRAME:
            window.save(out)

    try:
        fly_row(env, window, KeyboardReader(env.sim_config.ctrl_dt), HumanPilot(shared=True),
                ConstantController(0.0), seed=0, max_ticks=SNAP_FRAME + 1, before_frame=script)
    finally:
        env.close()
        window.close()
    print(out)


if __name__ == "__main__":
    default = Path(__file__).resolve().parents[1] / "docs" / "images" / "teleop.png"
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else default)
