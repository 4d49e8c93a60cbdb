"""The imitation loop with a person as the pilot (``orchardnav dagger --pilot human``).

Every flight the simulated pilot would fly or watch (the demonstrations of iteration 0, the
agent's roll-outs later) is flown in the window (`orchardnav.teleop`), one row after the other:
the person demonstrates, or watches the policy and takes over with the toggle. Flights the agent
flies alone need nobody and are flown as usual. Everything else (labelling, aggregating,
fitting, the result files) is the loop's own, so the workdir is like any other.

Resumable between rows and sittings: each finished flight's result is on disk; Esc ends the
sitting, the row being flown is flown again next time, and rerunning the same command goes on.
A workdir records who its pilot is (`PILOT_FILE`), so a person and the simulated pilot never
share one. R (restart) is off in the loop: a row is flown to its end.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from orchardnav.data.recorder import Recorder
from orchardnav.data.schema import EpisodeMeta
from orchardnav.errors import OrchardNavError
from orchardnav.eval.rollout import FlightSpec, RolloutConfig, simulated_flier
from orchardnav.imitation.loop import PILOT_FILE
from orchardnav.pilot.human import HumanPilot
from orchardnav.pilot.shared_control import FlightLog

ROWS_FILE = "human_rows.jsonl"
"""``W/human_rows.jsonl``: per row the person flew, how often and how late they took over."""
HUMAN_KINDS = ("keyboard", "gamepad")
"""How the person steers: ``--pilot human`` (keyboard) or ``human:gamepad``."""


class SittingEnded(Exception):
    """The person ended the sitting (Esc) during a row: that row is flown again next time."""


def check_pilot(workdir: Path, pilot: str) -> None:
    """Refuse a workdir flown by another pilot; mark a new one (``pilot``: ``human:KIND`` or
    ``simulated``)."""
    path = Path(workdir) / PILOT_FILE
    if path.is_file():
        had = json.loads(path.read_text()).get("pilot")
        if had != pilot:
            raise OrchardNavError(f"{workdir}: flown by the pilot {had!r}, not {pilot!r}; "
                                  f"pick another --workdir")
        return
    flown = any(Path(workdir).glob("iter_*/flights/*.json"))
    if pilot != "simulated":
        if flown:
            raise OrchardNavError(f"{workdir}: its flights were flown by the simulated pilot; a person "
                                  f"flies a workdir of their own (pick another --workdir)")
        Path(workdir).mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"pilot": pilot}) + "\n")


class PersonFlier:
    """A `eval.rollout.Flier`: the person flies (or watches) each flight in ``window``.

    Args:
        window: the `teleop.window.Window`.
        reader: the person's keys or gamepad (`teleop.devices`).
        realtime: pace at the control rate (False: as fast as it steps; tests).
        log: prints a line per row.
    """

    def __init__(self, window: Any, reader: Any, realtime: bool = True, log: Any = print,
                 rows_file: Path | None = None) -> None:
        self.window, self.reader, self.realtime, self.log = window, reader, realtime, log
        self.rows_file = rows_file
        self.rows: list[dict[str, Any]] = []
        """Per row flown: its flight, iteration, take-overs, reaction times and real-time factor;
        also appended to ``rows_file`` (JSON lines), which outlives the sitting."""

    def __call__(self, spec: FlightSpec, cfg: RolloutConfig, env: Any, agent: Any, rec: Recorder | None,
                 meta: EpisodeMeta | None) -> FlightLog:
        from orchardnav.teleop.session import fly_row, summary_line

        if spec.mode == "alone":  # nobody watches: the usual flight
            return simulated_flier(spec, cfg, env, agent, rec, meta)
        shared = spec.mode == "shared"
        if meta is not None:
            meta = EpisodeMeta.from_dict({**meta.to_dict(), "tags": [*meta.tags, "teleop", "pilot:human"],
                                          "controller": meta.controller if shared else None})
        summary = fly_row(env, self.window, _NoRestart(self.reader), HumanPilot(shared=shared),
                          agent if shared else None, seed=spec.seed, options=spec.reset_options(),
                          recorder=rec, meta=meta, realtime=self.realtime)
        if summary["outcome"] == "quit":
            raise SittingEnded(spec.key)
        self.log(summary_line(summary))
        kept = ("row", "outcome", "distance_m", "takeovers", "reactions_s", "reaction_mean_s",
                "realtime_factor")
        row = {"flight": spec.key, "iteration": spec.iteration, **{k: summary[k] for k in kept}}
        self.rows.append(row)
        if self.rows_file is not None:
            with open(self.rows_file, "a") as f:
                f.write(json.dumps(row) + "\n")
        return summary["log"]


class _NoRestart:
    """The reader with R (restart) ignored: in the loop a row is flown to its end."""

    def __init__(self, reader: Any) -> None:
        self._reader = reader

    def __getattr__(self, name: str) -> Any:
        return getattr(self._reader, name)

    def poll(self) -> Any:
        import dataclasses

        inp = self._reader.poll()
        return dataclasses.replace(inp, restart=False) if getattr(inp, "restart", False) else inp
