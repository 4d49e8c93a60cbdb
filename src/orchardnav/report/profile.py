"""`ReproduceProfile`: the scale of one reproduction of the paper's evaluation, and the named ones.

A profile is the loop every trained controller runs (a `DaggerProfile`; the controller and the
seed are set per loop) and the evaluation flights flown after it. It is saved as
``profile.yaml`` in the workdir; a rerun must ask for the same one. ``docs/reproduce.md``
gives the sizes and why (the number of flights from the power of the t-test).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from orchardnav.eval.evaluate import EVAL_ROWS
from orchardnav.imitation.profile import (
    DaggerProfile,
    named_profile,
    paper_profile,
    quick_profile,
    tiny_profile,
)
from orchardnav.world.conditions import FlightConditions

TRAINED = ("vae", "ross2013", "dronet")
"""Controllers that run the loop: the paper's and its two baselines."""
PRETRAINED = "dronet-pretrained"
"""Flown in the evaluation only: DroNet's published weights, converted (not trained)."""
ALL_CONTROLLERS = (*TRAINED, PRETRAINED)
"""Everything a reproduction can fly, in the report's order."""
NAMES = {"vae": "VAE controller", "ross2013": "baseline1 (Ross 2013)", "dronet": "baseline2 (DroNet)",
         PRETRAINED: "baseline2 (pre-trained)"}
"""The paper's names of the controllers."""


@dataclass(frozen=True)
class ReproduceProfile:
    """Scale of one reproduction: the loop, then the evaluation flights (``profile.yaml``)."""

    name: str = "paper"
    """Profile name (for reports)."""
    loop: DaggerProfile = field(default_factory=paper_profile)
    """The loop each trained controller runs (its ``controller`` and ``seed`` set per loop).
    Its training flights (``rollout_flights_per_row`` × rows per iteration) are the
    intervention-rate sample of each iteration."""
    controllers: tuple[str, ...] = ALL_CONTROLLERS
    """Controllers to reproduce: some of `ALL_CONTROLLERS`, ``vae`` among them."""
    training_rows: tuple[int, ...] = (0, 1)
    """Training rows of the distance evaluation (paper: two of the six)."""
    unseen_rows: tuple[int, ...] = EVAL_ROWS
    """Rows of the mixed orchard no loop flies (paper: two)."""
    distance_flights: int = 10
    """Flights per controller in the training rows, and again in the unseen rows (paper: 10)."""
    distance_weathers: tuple[str, ...] = ("sunny", "cloudy", "windy")
    """Weathers of the distance evaluation (paper: sunny, cloudy, windy)."""
    distance_times: tuple[str, ...] = ("morning", "afternoon")
    """Times of day of the distance evaluation (paper: morning, afternoon)."""
    orchards: tuple[str, ...] = ("walnut", "almond")
    """Unseen orchard presets (paper: walnut and almond, in late spring: their preset season)."""
    orchard_rows: tuple[int, ...] = (3, 4)
    """Rows flown in each unseen orchard (paper: two)."""
    orchard_flights_per_row: int = 3
    """Flights per row there, alternating morning and afternoon (paper: three)."""
    orchard_row_length: float | None = None
    """Row length there, m; None: the preset's (walnut 152.4 m, almond 146.3 m, as the paper)."""
    speeds: tuple[float, ...] = (0.6, 0.8, 1.0)
    """Forward speeds of the speed evaluation, m/s (paper: 0.6, 0.8, 1.0)."""
    speed_flights_per_row: int = 2
    """Flights per unseen row at each speed (paper: two, four trials per speed)."""
    latency_iterations: int = 200
    """Timed frames per controller for the processing time (after 20 of warm-up)."""
    histogram_ticks: int = 2000
    """Most training-set ticks per controller for the command histograms."""
    memory: int = 4
    """Latents the memory policy reads (``PolicyConfig.history``): beyond the paper, a VAE loop
    with that policy runs beside the paper's, and both fly rows with gaps (``docs/memory.md``);
    1: no memory loop."""
    memory_stride: int = 15
    """Ticks between the memory policy's latents (15 at 30 Hz: 0.5 s)."""
    gap_missing_rate: float = 0.25
    """Probability that a tree is missing in the gap flights (the mixed preset: 0.04)."""
    gap_flights_per_row: int = 4
    """Gap flights per training and unseen row, each flown alone and watched by both VAE loops'
    last policies."""
    mission_preset: str = "walnut"
    """The block a whole mission flies (``docs/mission.md``): this preset's orchard at the loop's
    speed, by the VAE loop's last policy with a row-end detector fitted on its loop."""
    mission_lanes: tuple[int, ...] | None = None
    """The lanes it flies, in order; None: every lane of the block."""
    mission_row_length: float | None = None
    """Row length of the block, m; None: the preset's (walnut 152.4 m)."""
    dronet_weights: str = ""
    """DroNet's Keras ``model_weights.h5`` for ``dronet-pretrained``; empty:
    ``$ORCHARDNAV_DRONET_WEIGHTS``."""

    def __post_init__(self) -> None:
        unknown = [c for c in self.controllers if c not in ALL_CONTROLLERS]
        if unknown or "vae" not in self.controllers or len(set(self.controllers)) != len(self.controllers):
            raise ValueError(
                f"controllers must be distinct names from {list(ALL_CONTROLLERS)}, vae among them; "
                f"got {list(self.controllers)}")
        if set(self.training_rows) - set(self.loop.rows):
            raise ValueError(f"training_rows {self.training_rows} must be loop rows {self.loop.rows}")
        if set(self.unseen_rows) & set(self.loop.rows):
            raise ValueError(f"unseen_rows {self.unseen_rows} must not be loop rows {self.loop.rows}")
        for name in ("training_rows", "unseen_rows", "distance_weathers", "distance_times",
                     "orchards", "orchard_rows", "speeds"):
            if not getattr(self, name):
                raise ValueError(f"{name} must name at least one")
        for name in ("distance_flights", "orchard_flights_per_row", "speed_flights_per_row",
                     "latency_iterations", "histogram_ticks", "memory", "memory_stride",
                     "gap_flights_per_row"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be ≥ 1, got {getattr(self, name)}")
        base = self.loop.conditions
        for w in self.distance_weathers:  # every planned flight's conditions must be valid
            for t in self.distance_times:
                base.replace(weather=w, time_of_day=t)
        for preset in self.orchards:
            FlightConditions(preset=preset, row_length=self.orchard_row_length)
        for s in self.speeds:
            base.replace(speed=s)
        base.replace(missing_rate=self.gap_missing_rate)
        FlightConditions(preset=self.mission_preset, row_length=self.mission_row_length)

    @property
    def trained(self) -> tuple[str, ...]:
        """The controllers of this profile that run the loop."""
        return tuple(c for c in self.controllers if c in TRAINED)


def reproduce_loop(loop: DaggerProfile, flights_per_row: int) -> DaggerProfile:
    """``loop`` as a reproduction runs it: ``flights_per_row`` training flights per row and
    iteration (the intervention-rate sample), and no evaluation flights of its own (the
    report flies those)."""
    return dataclasses.replace(loop, rollout_flights_per_row=flights_per_row, eval_flights=0,
                               eval_flights_per_row=0)


def paper_reproduce() -> ReproduceProfile:
    """The paper's scale (its loop profile, ``paper``), three training flights per row and
    iteration; meant for a GPU."""
    return ReproduceProfile(name="paper", loop=reproduce_loop(paper_profile(), 3))


STANDARD_VAE_EPOCHS = 6
"""Epochs of the standard profile's VAE fit (128 px, ≈ 20k frames; ``docs/reproduce.md``)."""


def standard_reproduce() -> ReproduceProfile:
    """The paper's VAE (128 px, latent 256, β = 3) and rows (73.15 m), with the quick profile's
    policy fitting, one pilot flight per row to start and one training flight per row and
    iteration; four distance flights a place where the paper flies ten, one flight a row in the
    unseen orchards' whole rows where it flies three (the first row's in the morning, the
    second's in the afternoon), and one a row at each speed where it flies two. One background
    run: 124.5 min of steps measured on a 2-core CPU (``docs/reproduce.md``)."""
    quick = quick_profile()
    paper = paper_profile()
    loop = dataclasses.replace(
        quick, name="standard", conditions=paper.conditions, sim=paper.sim,
        vae=dataclasses.replace(paper.vae, trainer=dataclasses.replace(quick.vae.trainer,
                                                                       epochs=STANDARD_VAE_EPOCHS)),
        policy=dataclasses.replace(quick.policy, model=dataclasses.replace(
            quick.policy.model, latent_dim=paper.vae.model.latent_dim)),
        ross2013=dataclasses.replace(quick.ross2013, model=paper.ross2013.model),
        dronet=dataclasses.replace(paper.dronet, trainer=dataclasses.replace(quick.dronet.trainer, epochs=6),
                                   frame_size=paper.vae.model.image_size),
    )
    return ReproduceProfile(name="standard", loop=reproduce_loop(loop, 1), distance_flights=4,
                            orchard_flights_per_row=1, speed_flights_per_row=1)


REPRODUCE_QUICK_VAE_EPOCHS = 3
"""Epochs of the VAE's fit in the quick reproduction (the quick loop's: 5, over its ≈ 32k
frames; 20 of 30 before the loop's VAE-only flights)."""
REPRODUCE_QUICK_DRONET_EPOCHS = 7
"""Epochs of each DroNet fit in the quick reproduction (the quick loop's: 10). Both fits are cut
to about two thirds of the quick loop's, so that the whole report fits an hour on a 2-core CPU
(`docs/reproduce.md`, *Time*)."""


def quick_reproduce() -> ReproduceProfile:
    """The quick loop (20 m rows, 96 px) with three training flights per row and iteration
    (18 per iteration: `docs/reproduce.md` gives the power), its VAE and DroNet fits cut to
    `REPRODUCE_QUICK_VAE_EPOCHS` and `REPRODUCE_QUICK_DRONET_EPOCHS`, the paper's evaluation
    flights, and the unseen orchards' rows cut to 40 m."""
    quick = quick_profile()
    loop = dataclasses.replace(
        quick,
        vae=dataclasses.replace(quick.vae, trainer=dataclasses.replace(
            quick.vae.trainer, epochs=REPRODUCE_QUICK_VAE_EPOCHS)),
        dronet=dataclasses.replace(quick.dronet, trainer=dataclasses.replace(
            quick.dronet.trainer, epochs=REPRODUCE_QUICK_DRONET_EPOCHS)),
    )
    return ReproduceProfile(name="quick", loop=reproduce_loop(loop, 3),
                            orchard_row_length=40.0, latency_iterations=100, histogram_ticks=1500)


def tiny_reproduce() -> ReproduceProfile:
    """Seconds: the tiny loop on one row (two training flights an iteration), one flight where
    the paper flies ten, 6 m rows everywhere."""
    loop = dataclasses.replace(reproduce_loop(tiny_profile(), 2), rows=(1,))
    return ReproduceProfile(
        name="tiny", loop=loop, training_rows=(1,), unseen_rows=(6,), distance_flights=1,
        orchards=("walnut",), orchard_rows=(3,), orchard_flights_per_row=1, orchard_row_length=6.0,
        speeds=(0.6, 1.0), speed_flights_per_row=1, latency_iterations=5, histogram_ticks=50,
        memory=2, memory_stride=4, gap_flights_per_row=1, mission_lanes=(1, 2), mission_row_length=6.0,
    )


PROFILES = {"paper": paper_reproduce, "standard": standard_reproduce, "quick": quick_reproduce,
            "tiny": tiny_reproduce}
"""Named reproduction profiles (factories)."""


def get_reproduce_profile(name: str, **overrides: Any) -> ReproduceProfile:
    """Profile ``name`` with top-level fields replaced (``controllers=…``)."""
    return named_profile(PROFILES, name, overrides)
