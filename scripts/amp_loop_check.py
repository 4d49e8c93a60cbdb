"""Does a VAE trained under mixed precision give a controller that flies as well as float32's?

Refits iteration 0 of a finished VAE loop (``orchardnav dagger`` or one loop of ``orchardnav
reproduce``: its VAE, then the policy) with the VAE under ``--amp`` (bfloat16 by default) and
every other setting and seed the same, then flies both iteration-0 policies, the loop's and the
refit's, on the same flights, the pilot watching, and compares them flight by flight. With
``--vae-epochs N`` both VAEs are refitted for N epochs, one in float32 (``amp: off``) and one
under ``--amp``: a shorter check where bfloat16 is emulated.

    .venv/bin/python scripts/amp_loop_check.py runs/reproduce-quick2/seed_0/vae runs/amp-check

On a CPU without native bfloat16 torch emulates it: the numbers are bfloat16's, the speed is
not (about 11 times slower than float32 on the quick VAE on an AVX2 CPU). Writes
``OUT/summary.json``; rerun to continue (each step is kept).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import time
from pathlib import Path

import numpy as np

from orchardnav.config import load_yaml
from orchardnav.eval.evaluate import evaluate
from orchardnav.eval.metrics import distance_before_failure, student_ttest
from orchardnav.imitation.loop import PROFILE_FILE
from orchardnav.imitation.profile import DaggerProfile
from orchardnav.imitation.steps import DATASET_DIR, fit, rollout_config


def _last_losses(run: Path) -> dict[str, float]:
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines() if line.strip()]
    epochs = [r for r in rows if "epoch" in r]
    return {k: float(epochs[-1][k]) for k in ("train_loss", "val_loss") if k in epochs[-1]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("loop", type=Path, help="a finished VAE loop's workdir (its iteration 0 is refitted)")
    ap.add_argument("out", type=Path, help="where the refit and the flights go")
    ap.add_argument("--amp", default="bf16", help="the refit VAE's --amp (default bf16)")
    ap.add_argument("--flights-per-row", type=int, default=3)
    ap.add_argument("--rows", default="0,1,2,3,4,5,6,7", help="training rows 0-5 and unseen rows 6, 7")
    ap.add_argument("--seed", type=int, default=500, help="seeds the comparison flights")
    ap.add_argument("--vae-epochs", type=int, default=None,
                    help="refit both VAEs, float32 and --amp, for this many epochs (default: the loop's own)")
    args = ap.parse_args()

    profile = load_yaml(DaggerProfile, args.loop / PROFILE_FILE)
    if profile.controller != "vae":
        raise SystemExit(f"{args.loop}: a {profile.controller} loop; the check refits a VAE loop")
    epochs = args.vae_epochs or profile.vae.trainer.epochs
    a, b = "fp32", args.amp
    arms = {b: args.out / "loop"}
    if args.vae_epochs:
        arms = {a: args.out / "loop-fp32", **arms}
    policies = {a: args.loop / "iter_0" / "policy"}
    fit_s = {}
    for name, work in arms.items():
        refit = dataclasses.replace(profile, vae=dataclasses.replace(profile.vae, trainer=dataclasses.replace(
            profile.vae.trainer, amp="off" if name == a else args.amp, epochs=epochs)))
        if not (work / DATASET_DIR).is_dir():
            work.mkdir(parents=True, exist_ok=True)
            shutil.copytree(args.loop / DATASET_DIR, work / f".{DATASET_DIR}.tmp", dirs_exist_ok=True)
            (work / f".{DATASET_DIR}.tmp").rename(work / DATASET_DIR)
        start = time.perf_counter()
        policies[name] = fit(refit, 0, work)
        fit_s[name] = round(time.perf_counter() - start, 1)

    rows = [int(r) for r in args.rows.split(",")]
    cfg = rollout_config(profile, record=False)
    docs = {}
    for name, run in policies.items():
        docs[name] = evaluate(run, args.out / "flights" / name, profile.conditions, rows=rows,
                              flights_per_row=args.flights_per_row, seed=args.seed, rollout=cfg,
                              progress=False)
    rates = {k: [f["intervention_rate"] for f in d["flights"]] for k, d in docs.items()}
    dist = {k: [distance_before_failure(f) for f in d["flights"]] for k, d in docs.items()}
    diff = np.subtract(rates[b], rates[a])
    summary = {
        "loop": str(args.loop), "amp": args.amp, "vae_epochs": epochs, "refit_s": fit_s,
        "flights": len(rates[a]),
        "vae_losses": {k: _last_losses(p.parent / "vae") for k, p in policies.items()},
        "policy_losses": {k: _last_losses(p) for k, p in policies.items()},
        "intervention_rate_mean": {k: float(np.mean(v)) for k, v in rates.items()},
        "distance_before_failure_m_mean": {k: float(np.mean(v)) for k, v in dist.items()},
        "paired_rate_difference_mean": float(diff.mean()),
        "paired_rate_difference_sd": float(diff.std(ddof=1)) if len(diff) > 1 else 0.0,
        "student": student_ttest(rates[b], rates[a]),
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
