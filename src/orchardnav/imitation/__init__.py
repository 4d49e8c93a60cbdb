"""orchardnav.imitation: the intervention-based imitation loop (HG-DAgger).

``profile`` (how big a run is), ``plan`` (which flights each iteration flies), ``steps`` (roll
out → label → aggregate → fit) and ``loop`` (the resumable workdir that strings them together)::

    from orchardnav.imitation import get_profile, run_dagger
    summary = run_dagger("runs/q", get_profile("quick"))
"""

from orchardnav.imitation.loop import PROFILE_FILE, SUMMARY_FILE, draw_plots, run_dagger, summarize
from orchardnav.imitation.plan import FINAL, VAE_ONLY_TAG, condition_plan, flight_specs, iteration_dir
from orchardnav.imitation.profile import (
    POLICY_STATE,
    PROFILES,
    DaggerProfile,
    get_profile,
    paper_profile,
    quick_profile,
    tiny_profile,
)
from orchardnav.imitation.steps import DATASET_DIR, aggregate, fit, label, roll_out

__all__ = [
    "DATASET_DIR",
    "FINAL",
    "POLICY_STATE",
    "PROFILES",
    "PROFILE_FILE",
    "SUMMARY_FILE",
    "VAE_ONLY_TAG",
    "DaggerProfile",
    "aggregate",
    "condition_plan",
    "draw_plots",
    "fit",
    "flight_specs",
    "get_profile",
    "iteration_dir",
    "label",
    "paper_profile",
    "quick_profile",
    "roll_out",
    "run_dagger",
    "summarize",
    "tiny_profile",
]
