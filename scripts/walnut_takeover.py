"""A loop's last policy in the walnut block's lanes, watched by the loop's pilot and by the same
pilot reacting after its alerted delay: collisions, and who was flying at each.

    python scripts/walnut_takeover.py --loop runs/reproduce-quick3/seed_2/vae --out runs/walnut-pilot

Writes ``OUT/summary.json`` (per pilot: collisions, take-overs per flight, the pilot's share of
the ticks, and for each collision whether the pilot was flying and for how long, s); each arm's
flights are in ``OUT/<pilot>/flights/`` and a rerun reads them back (docs/mission.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from orchardnav.config import load_yaml
from orchardnav.eval.metrics import sample_summary
from orchardnav.eval.rollout import FlightResult, FlightSpec, RolloutConfig, run_flights
from orchardnav.imitation import DaggerProfile
from orchardnav.imitation.plan import iteration_dir


def collision(result: FlightResult, ctrl_dt: float) -> dict[str, object]:
    """Who flew a collided flight's last tick, and for how long before it, s."""
    pilot = result.pilot[::-1]
    run = int(pilot.argmin()) if not pilot.all() else len(pilot)
    return {"flight": result.spec.key, "pilot_flying": bool(pilot[0]), "pilot_for_s": run * ctrl_dt}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loop", type=Path, required=True, help="A dagger workdir (profile.yaml, iter_N/).")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--rows", default="0,1,2,3,4,5,6,7", help="Walnut lanes.")
    parser.add_argument("--flights", type=int, default=2, help="Flights per lane and pilot.")
    parser.add_argument("--row-length", type=float, default=60.0, help="Lane length, m.")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()

    profile = load_yaml(DaggerProfile, args.loop / "profile.yaml")
    policy = iteration_dir(args.loop, profile.iterations) / "policy"
    base = profile.conditions.replace(preset="walnut", missing_rate=None, protrude_rate=None,
                                      row_length=args.row_length)
    watch = profile.pilot.intervention
    pilots = {"default": profile.pilot,
              "fast": dataclasses.replace(profile.pilot, intervention=dataclasses.replace(
                  watch, reaction_delay=watch.alerted_reaction_delay))}
    rows = [int(r) for r in args.rows.split(",")]
    doc = {}
    for name, pilot in pilots.items():
        specs = [FlightSpec(key=f"r{r}-{j}", mode="shared", controller=str(policy),
                            conditions=base.replace(row=r), seed=1000 * r + j)
                 for r in rows for j in range(args.flights)]
        results = run_flights(specs, RolloutConfig(sim=profile.sim, pilot=pilot, record=False),
                              args.out / name, workers=args.workers, progress=True, desc=name)
        crashed = [r for r in results if r.metrics["outcome"] == "collision"]
        doc[name] = {"reaction_delay_s": list(pilot.intervention.reaction_delay), "flights": len(results),
                     "collisions": len(crashed),
                     "takeovers_per_flight": sample_summary([float(r.metrics["failures"]) for r in results]),
                     "pilot_share": sample_summary([float(r.metrics["intervention_rate"]) for r in results]),
                     "collided": [collision(r, profile.sim.ctrl_dt) for r in crashed]}
        print(f"{name}: {len(crashed)} of {len(results)} flights collided; at each the pilot flying: "
              f"{[c['pilot_flying'] for c in doc[name]['collided']]}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
