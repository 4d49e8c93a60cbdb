"""`DaggerProfile`: the scale and settings of one run of the imitation loop, and the named ones.

A profile is saved as ``profile.yaml`` in its workdir; a rerun must ask for the same one. The
named profiles (`PROFILES`) are ``paper`` (the paper's scale, for a GPU), ``quick`` (a 2-core
CPU, about 22 minutes on a quiet one) and ``tiny`` (seconds, for tests); their measured results are in
``docs/dagger.md``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from orchardnav.config import INSTRUMENT_VERSION
from orchardnav.errors import OrchardNavError
from orchardnav.keys import STATE_NAMES
from orchardnav.models.builtin import is_builtin
from orchardnav.models.dronet import DroNetConfig
from orchardnav.models.features import Ross2013FeatureConfig
from orchardnav.models.policy import PolicyConfig
from orchardnav.models.registry import CONTROLLERS
from orchardnav.models.ross2013 import Ross2013Config
from orchardnav.models.vae import VAEConfig
from orchardnav.pilot.shared_control import PilotConfig
from orchardnav.sim.config import SimConfig
from orchardnav.train.dronet import DroNetTrainConfig
from orchardnav.train.policy import PolicyTrainConfig
from orchardnav.train.ross2013 import Ross2013TrainConfig
from orchardnav.train.trainer import TrainerConfig
from orchardnav.train.vae import VAETrainConfig
from orchardnav.world.conditions import FlightConditions


@dataclass(frozen=True)
class DaggerProfile:
    """Scale and settings of one run of the imitation loop (saved as ``profile.yaml``)."""

    name: str = "paper"
    """Profile name (for reports)."""
    instrument: int = INSTRUMENT_VERSION
    """The measuring instrument's version the loop's numbers come from (`config.INSTRUMENT_VERSION`)."""
    controller: str = "vae"
    """What learns: ``vae`` (VAE + latent policy) or a baseline (its default config)."""
    iterations: int = 3
    """Intervention iterations after the initial demonstrations (paper: 3)."""
    conditions: FlightConditions = field(default_factory=FlightConditions)
    """What every flight shares: the orchard (paper: the mixed-species one), its layout seed,
    row length, speed and height. Row, season, time of day and weather are set per flight from
    the fields below."""
    rows: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    """Training rows (paper: six)."""
    seasons: tuple[str, ...] = ("summer", "autumn", "winter")
    """Seasons the flights are drawn from (paper: summer, autumn, winter)."""
    times_of_day: tuple[str, ...] = ("morning", "noon", "afternoon")
    """Times of day drawn from."""
    weathers: tuple[str, ...] = ("sunny", "cloudy")
    """Weathers drawn from."""
    demo_seasons: tuple[str, ...] = ()
    """Seasons of iteration 0's demonstration flights (paper: summer and autumn); empty: `seasons`.
    The VAE-only flights and the evaluation flights are drawn from all of `seasons`."""
    iteration_seasons: tuple[str, ...] = ()
    """Seasons of the agent's flights of iterations ≥ 1 (paper: autumn and winter); empty: `seasons`."""
    replay_flights: bool = False
    """Fly the same flights every iteration (same seeds, start poses, disturbances and
    conditions), the final flights too: the ablation of the paper's new flights per iteration."""
    demo_flights_per_row: int = 1
    """Iteration 0: pilot flights per row whose ticks are the initial demonstrations."""
    vae_flights_per_row: int = 4
    """Iteration 0: further pilot flights per row that feed the VAE only (see `label_vae_flights`)."""
    label_vae_flights: bool = False
    """The VAE-only flights give the policy demonstrations too, labelled with the pilot's own
    commands, in every season they fly (the paper: its VAE images are unlabelled)."""
    rollout_flights_per_row: int = 1
    """Iterations ≥ 1: agent flights per row under the pilot's watch."""
    eval_flights_per_row: int = 1
    """After the last iteration: flights per row of the final policy (not aggregated); 0: none."""
    eval_flights: int = 0
    """Evaluation flights of every fitted policy (iterations 0…N): each flown twice, alone and
    under the pilot's watch, on the same rows, conditions and seeds for every policy, apart from
    the training flights; measured, not aggregated. 0: none."""
    eval_reference: tuple[str, ...] = ()
    """Reference controllers (``builtin:straight``…) flown watched on the evaluation flights
    once per run, for the policies' rates to be read against (``W/reference/``)."""
    eval_rows: tuple[int, ...] = ()
    """Rows the evaluation flights turn over, training rows and unseen ones alike (the mixed
    orchard's 6 and 7 are never trained on); empty: the training rows."""
    retrain_vae: bool = False
    """Refit the VAE from scratch on all frames every iteration (the paper fits it once)."""
    finetune_vae_epochs: int = 0
    """Every iteration ≥ 1, go on fitting the last VAE on all frames so far (the agent's
    too) for this many epochs; 0: the paper's VAE, fitted once on iteration 0's frames."""
    seed: int = 0
    """Seeds every flight and fit."""
    sim: SimConfig = field(default_factory=SimConfig)
    """The simulated drone and camera."""
    pilot: PilotConfig = field(default_factory=PilotConfig)
    """The simulated pilot."""
    vae: VAETrainConfig = field(default_factory=VAETrainConfig)
    """How the VAE is fitted."""
    policy: PolicyTrainConfig = field(default_factory=PolicyTrainConfig)
    """How the policy is fitted."""
    ross2013: Ross2013TrainConfig = field(default_factory=Ross2013TrainConfig)
    """How baseline1 is fitted (``controller: ross2013``)."""
    dronet: DroNetTrainConfig = field(default_factory=DroNetTrainConfig)
    """How baseline2 is fitted (``controller: dronet``); ``dronet-pretrained`` takes its own
    defaults."""

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if self.iterations < 0:
            raise ValueError(f"iterations must be ≥ 0, got {self.iterations}")
        if not self.rows or min(self.rows) < 0:
            raise ValueError(f"rows must be one or more lane indices ≥ 0, got {self.rows}")
        if self.demo_flights_per_row < 1:
            raise ValueError(f"demo_flights_per_row must be ≥ 1, got {self.demo_flights_per_row}")
        if self.retrain_vae and self.finetune_vae_epochs:
            raise ValueError("retrain_vae and finetune_vae_epochs exclude each other")
        for name in ("vae_flights_per_row", "eval_flights_per_row", "eval_flights", "finetune_vae_epochs"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be ≥ 0, got {getattr(self, name)}")
        if self.rollout_flights_per_row < 1:
            raise ValueError(f"rollout_flights_per_row must be ≥ 1, got {self.rollout_flights_per_row}")
        if not (self.seasons and self.times_of_day and self.weathers):
            raise ValueError("seasons, times_of_day and weathers must each name at least one")
        for name in ("demo_seasons", "iteration_seasons"):
            if not set(getattr(self, name)) <= set(self.seasons):
                raise ValueError(f"{name} must be among seasons {self.seasons}, got {getattr(self, name)}")
        for name in self.eval_reference:
            if not is_builtin(name):
                raise ValueError(f"eval_reference names built-in controllers (builtin:…), got {name!r}")
        if self.eval_rows and min(self.eval_rows) < 0:
            raise ValueError(f"eval_rows must be lane indices ≥ 0, got {self.eval_rows}")
        for s in self.seasons:  # every planned flight's conditions must be valid
            for t in self.times_of_day:
                for w in self.weathers:
                    self.conditions.replace(season=s, time_of_day=t, weather=w)
        if self.vae.model.image_size > min(self.sim.image_width, self.sim.image_height):
            raise ValueError(
                f"the VAE's image_size ({self.vae.model.image_size}) exceeds the camera image "
                f"({self.sim.image_width}×{self.sim.image_height})"
            )


# The policy sees the state without its yaw rate. In simulation the pilot's sticks are smooth,
# so the yaw rate is the last command, lagged: on the pilot's ticks it alone explains R² ≈ 0.97
# of the command (ridge regression, quick profile). A policy given it learns to keep turning the
# way it turns (the "copycat" failure of imitation from observation histories) and flies worse
# than a constant command; without it, the steering must come from the camera.
POLICY_STATE = tuple(name for name in STATE_NAMES if name != "yaw_rate")


SCHEDULES = {"paper": (("summer", "autumn"), ("autumn", "winter")), "all": ((), ())}
"""Named season schedules: (demonstration seasons, iteration seasons); empty: every season."""


def paper_profile() -> DaggerProfile:
    """The paper's scale: 30 pilot flights of the six 73 m rows, six of them the initial
    demonstrations, three iterations, 128×128 frames. Meant for a GPU."""
    demo, iterations = SCHEDULES["paper"]
    return DaggerProfile(
        name="paper",
        demo_seasons=demo,
        iteration_seasons=iterations,
        pilot=PilotConfig(),
        policy=PolicyTrainConfig(model=PolicyConfig(state_inputs=POLICY_STATE)),
    )


QUICK_ENSEMBLE = 5
"""MLPs in the quick profile's policy (the paper: one; ``docs/learning.md`` says why five)."""
QUICK_SIDE = 96
"""The quick profile's camera and VAE input side, px (the paper: 128; ``docs/learning.md``
measures 64 against 96)."""


QUICK_EVAL_FLIGHTS = 8
"""Evaluation flights of each fitted policy in the quick profile, each flown watched and alone
(12 until the instrument's version 2: eight keep a seed of the loop within its time, ``README.md``)."""
QUICK_POLICY_EPOCHS = 10
"""Epochs of the quick policy's fit over its ≈ 32k demonstrations (the pilot's commands on all
30 flights of iteration 0): about the gradient steps that 30 epochs over the six demonstrations
alone were, which holds the fits' time down (``docs/learning.md``)."""
QUICK_VAE_FLIGHTS_PER_ROW = 4
"""Pilot flights per row in the quick profile that feed its VAE only, in every season: with the
demonstrations, five times their frames (the paper's VAE set is 4.7× its demonstrations)."""
QUICK_VAE_EPOCHS = 5
"""Epochs of the quick VAE's fit: about as many gradient steps over its ≈ 32k frames as 30
epochs over the demonstrations' 6.5k were (``docs/learning.md``)."""
QUICK_EVAL_ROWS = (0, 1, 2, 3, 4, 5, 6, 7)
"""The rows the quick profile's evaluation flights turn over: the six training rows, then the
mixed orchard's unseen rows 6 and 7."""
QUICK_DRONET_EPOCHS = 10
"""Epochs of DroNet's fit in the quick profile (``docs/reproduce.md`` says how it was sized)."""


def sized_ross2013(side: int) -> Ross2013TrainConfig:
    """Baseline1 reading ``side`` px frames, as the VAE does, fitted on every episode (as the
    quick policy; α is still chosen by cross-validation over the episodes)."""
    return Ross2013TrainConfig(model=Ross2013Config(features=Ross2013FeatureConfig(image_size=side)),
                               val_fraction=0.0, progress=False)


def sized_dronet(side: int, trainer: TrainerConfig) -> DroNetTrainConfig:
    """Baseline2 on ``side`` px RGB frames, fitted by ``trainer`` without a held-out split (as the
    quick policy)."""
    return DroNetTrainConfig(model=DroNetConfig(image_size=side), frame_size=side,
                             trainer=dataclasses.replace(trainer, val_fraction=0.0, patience=0))


def quick_profile() -> DaggerProfile:
    """Scaled down for a 2-core CPU: 20 m rows, one demonstration and `QUICK_VAE_FLIGHTS_PER_ROW`
    VAE-only pilot flights per row, the paper's schedule of seasons, a `QUICK_SIDE` px camera and
    a small VAE (latent 128, `QUICK_VAE_EPOCHS` epochs). The policy reads the latent mean: the
    posterior of a briefly trained VAE is close to the prior, so a sampled z is mostly noise.
    β is the paper's 3 scaled by the pixel count (96² / 128²): the reconstruction term is summed
    over pixels, so on smaller frames the paper's β weighs the KL term more and the latent
    collapses (``docs/dagger.md`` has the measurements).

    Four departures from the paper (``docs/learning.md`` measures each): the VAE-only flights'
    pilot commands are demonstrations too (`label_vae_flights`: the six demonstrations alone
    leave a policy that predicts nothing on other flights), the policy is fitted on every
    demonstration for `QUICK_POLICY_EPOCHS` epochs (no episode held out, no early stopping on a
    few hundred held-out ticks), it is the mean of `QUICK_ENSEMBLE` MLPs, and the camera is
    96 px rather than 64 (the bare trees of winter are a pixel wide at 64). ``--paper-policy``
    (see `paper_policy`) puts the paper's policy fitting back. Every fitted policy flies
    `QUICK_EVAL_FLIGHTS` evaluation flights over `QUICK_EVAL_ROWS`, and the fly-straight
    reference flies them once."""
    trainer = TrainerConfig(epochs=30, batch_size=32, lr=1e-3, patience=0, device="cpu", progress=False)
    demo, iterations = SCHEDULES["paper"]
    return DaggerProfile(
        name="quick",
        conditions=FlightConditions(row_length=20.0),
        demo_seasons=demo,
        iteration_seasons=iterations,
        eval_rows=QUICK_EVAL_ROWS,
        eval_reference=("builtin:straight",),
        demo_flights_per_row=1,
        vae_flights_per_row=QUICK_VAE_FLIGHTS_PER_ROW,
        label_vae_flights=True,
        sim=SimConfig(image_width=QUICK_SIDE, image_height=QUICK_SIDE),
        pilot=PilotConfig(),
        vae=VAETrainConfig(
            model=VAEConfig(image_size=QUICK_SIDE, latent_dim=128, channels=(16, 32, 64, 128, 128)),
            beta=3.0 * (QUICK_SIDE / 128) ** 2,
            trainer=dataclasses.replace(trainer, epochs=QUICK_VAE_EPOCHS),
            recon_grid=8,
        ),
        eval_flights=QUICK_EVAL_FLIGHTS,
        ross2013=sized_ross2013(QUICK_SIDE),
        dronet=sized_dronet(QUICK_SIDE, dataclasses.replace(trainer, epochs=QUICK_DRONET_EPOCHS, lr=3e-4)),
        policy=PolicyTrainConfig(
            model=PolicyConfig(hidden=(256, 256), latent_dim=128, state_inputs=POLICY_STATE,
                               ensemble=QUICK_ENSEMBLE),
            trainer=dataclasses.replace(trainer, epochs=QUICK_POLICY_EPOCHS, batch_size=128,
                                        val_fraction=0.0, patience=0),
            sample_latent=False,
        ),
    )


def tiny_profile() -> DaggerProfile:
    """One short row, one iteration, tiny networks: the loop end to end in seconds (tests)."""
    trainer = TrainerConfig(epochs=1, batch_size=16, lr=1e-3, patience=0, device="cpu", progress=False,
                            val_fraction=0.0)
    return DaggerProfile(
        name="tiny",
        iterations=1,
        conditions=FlightConditions(row_length=6.0),
        rows=(2,),
        seasons=("summer",),
        demo_flights_per_row=1,
        vae_flights_per_row=0,
        eval_flights_per_row=0,
        sim=SimConfig(image_width=32, image_height=32, max_time_s=12.0),
        pilot=PilotConfig(),
        vae=VAETrainConfig(model=VAEConfig(image_size=32, latent_dim=8, channels=(4, 8, 8, 8, 8)),
                           trainer=trainer, recon_grid=0),
        policy=PolicyTrainConfig(model=PolicyConfig(hidden=(16, 16)), trainer=trainer),
        ross2013=sized_ross2013(32),
        dronet=sized_dronet(32, trainer),
    )


def paper_policy(profile: DaggerProfile) -> DaggerProfile:
    """``profile`` with the quick profile's departures in fitting the policy undone: one MLP,
    early stopping on a held-out tenth of the episodes (patience 5), the take-overs weighed as
    the demonstrations."""
    policy = dataclasses.replace(
        profile.policy, model=dataclasses.replace(profile.policy.model, ensemble=1),
        trainer=dataclasses.replace(profile.policy.trainer, val_fraction=0.1, patience=5),
        intervention_weight=1.0)
    return dataclasses.replace(profile, policy=policy)


def demonstrations_only(
    profile: DaggerProfile, vae_epochs: int = 30, policy_epochs: int = 30
) -> DaggerProfile:
    """``profile``'s iteration 0 alone as the quick profile had it before its VAE-only flights:
    the demonstrations in every season, the VAE fitted on them for ``vae_epochs`` epochs and the
    policy for ``policy_epochs``, no iterations (the closed-loop tests of a policy fitted on
    demonstrations)."""
    vae = dataclasses.replace(profile.vae, trainer=dataclasses.replace(
        profile.vae.trainer, epochs=vae_epochs))
    policy = dataclasses.replace(profile.policy, trainer=dataclasses.replace(
        profile.policy.trainer, epochs=policy_epochs))
    return dataclasses.replace(profile, iterations=0, vae_flights_per_row=0, demo_seasons=(), vae=vae,
                               policy=policy)


def with_memory(profile: DaggerProfile, history: int, stride: int | None = None) -> DaggerProfile:
    """``profile`` whose VAE policy reads ``history`` latents, ``stride`` ticks apart (default:
    `PolicyConfig`'s), stacked (``docs/memory.md``); 1 is the paper's memoryless policy."""
    model = profile.policy.model
    try:
        model = dataclasses.replace(model, history=history, history_stride=stride or model.history_stride)
        return dataclasses.replace(profile, policy=dataclasses.replace(profile.policy, model=model))
    except ValueError as exc:
        raise OrchardNavError(f"memory {history}, stride {stride}: {exc}") from exc


def with_camera(profile: DaggerProfile, side: int) -> DaggerProfile:
    """``profile`` with a square ``side`` px camera and VAE input (a multiple of 32), its β
    scaled by the pixel count so that the KL term weighs as much per pixel as before
    (``with_camera(quick_profile(), 64)`` is the quick profile before ``docs/learning.md``)."""
    old = profile.vae.model.image_size
    try:
        vae = dataclasses.replace(
            profile.vae, model=dataclasses.replace(profile.vae.model, image_size=side),
            beta=profile.vae.beta * (side / old) ** 2)
        sim = dataclasses.replace(profile.sim, image_width=side, image_height=side)
        return dataclasses.replace(profile, sim=sim, vae=vae)
    except ValueError as exc:
        raise OrchardNavError(f"camera side {side}: {exc}") from exc


PROFILES = {"paper": paper_profile, "quick": quick_profile, "tiny": tiny_profile}
"""Named profiles (factories)."""


def named_profile(profiles: dict[str, Any], name: str, overrides: dict[str, Any]) -> Any:
    """``profiles[name]()`` with its top-level fields replaced by the ``overrides`` not None; an
    unknown name or a bad value is one error naming the profile."""
    if name not in profiles:
        raise OrchardNavError(f"unknown profile {name!r}; expected one of {sorted(profiles)}")
    try:
        return dataclasses.replace(profiles[name](), **{k: v for k, v in overrides.items() if v is not None})
    except (TypeError, ValueError, OrchardNavError) as exc:
        raise OrchardNavError(f"profile {name!r}: {exc}") from exc


def get_profile(name: str, **overrides: Any) -> DaggerProfile:
    """Profile ``name`` with top-level fields replaced (``iterations=…``, ``controller=…``)."""
    return named_profile(PROFILES, name, overrides)


def with_schedule(profile: DaggerProfile, name: str) -> DaggerProfile:
    """``profile`` with the season schedule ``name`` of `SCHEDULES`: ``paper`` (demonstrations in
    summer and autumn, iterations in autumn and winter, as the paper's flights) or ``all``."""
    if name not in SCHEDULES:
        raise OrchardNavError(f"--schedule {name!r}: one of {', '.join(SCHEDULES)}")
    demo, iterations = SCHEDULES[name]
    try:
        return dataclasses.replace(profile, demo_seasons=demo, iteration_seasons=iterations)
    except ValueError as exc:
        raise OrchardNavError(f"--schedule {name}: {exc}") from exc
