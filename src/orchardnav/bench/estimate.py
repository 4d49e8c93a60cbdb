"""How long one imitation loop would take on a machine, from that machine's measured rates.

The loop's work is counted from its profile: ticks flown (each flight taken to its row's end,
the longest it can be), frames and epochs of the VAE fit, and the policy fits' samples. Each
count is divided by a rate that ``orchardnav bench train`` and ``orchardnav bench rollout``
measured on the machine in question, so the estimate is only as good as those rates. The
fits' epochs are an upper bound where early stopping is on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from orchardnav.errors import OrchardNavError
from orchardnav.imitation.plan import flight_specs, labelled
from orchardnav.imitation.profile import DaggerProfile
from orchardnav.world.presets import PRESETS


@dataclass(frozen=True)
class MeasuredRates:
    """Throughputs measured on one machine."""

    vae_images_per_s: float
    """VAE training step, images/s (``bench train``: ``vae_images_per_s``)."""
    vae_encode_images_per_s: float
    """VAE encoder forward pass, images/s (``bench train``: ``vae_encode_images_per_s``)."""
    policy_samples_per_s: float
    """Latent-policy training on precomputed latents, samples/s, one MLP
    (``bench train``: ``policy_latents_samples_per_s``)."""
    rollout_ticks_per_s: float
    """Simulated flight ticks/s over all roll-out workers (``bench rollout``: ``ticks_per_s``)."""

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not value > 0:
                raise OrchardNavError(f"rate {name} must be > 0, got {value}")

    @classmethod
    def from_bench(cls, train: dict[str, Any], rollout: dict[str, Any]) -> MeasuredRates:
        """From the JSON of ``bench train`` and ``bench rollout``; a missing or non-numeric rate
        is one error naming the benchmark and the key."""

        def rate(doc: dict[str, Any], bench: str, key: str) -> float:
            try:
                return float(doc[key])
            except (KeyError, TypeError, ValueError):
                raise OrchardNavError(
                    f"benchmark JSON lacks a number at {key!r}: give the output of "
                    f"`orchardnav bench {bench} --json`") from None

        return cls(rate(train, "train", "vae_images_per_s"), rate(train, "train", "vae_encode_images_per_s"),
                   rate(train, "train", "policy_latents_samples_per_s"),
                   rate(rollout, "rollout", "ticks_per_s"))


def ticks_per_flight(profile: DaggerProfile) -> float:
    """Control ticks of one flight to its row's end: row length / speed × control rate."""
    c = profile.conditions
    length = c.row_length if c.row_length is not None else PRESETS[c.preset].row_length
    return length / c.speed * profile.sim.ctrl_hz


def loop_work(profile: DaggerProfile, intervention_rate: float = 0.2) -> dict[str, float]:
    """What one loop of ``profile`` (controller ``vae``) does, counted.

    Args:
        profile: the loop.
        intervention_rate: share of the agent flights' ticks the pilot flies (and so adds to
            the policy's data), for counting the later policy fits.

    Returns:
        ``ticks`` flown, ``vae_images`` seen by the VAE fit(s), ``encoded_images`` (frames
        encoded to latents for the policy fits) and ``policy_samples`` (samples × epochs ×
        MLPs over all policy fits).
    """
    if profile.controller != "vae":
        raise OrchardNavError(f"the estimate counts the VAE controller's loop, not {profile.controller!r}")
    if not 0.0 <= intervention_rate <= 1.0:
        raise OrchardNavError(f"intervention_rate must be in [0, 1], got {intervention_rate}")
    per_flight = ticks_per_flight(profile)
    rows = len(profile.rows)
    demo_ticks = sum(labelled(profile, s.tags) for s in flight_specs(profile, 0, None)) * per_flight
    vae_ticks = rows * (profile.demo_flights_per_row + profile.vae_flights_per_row) * per_flight
    agent_ticks = rows * profile.rollout_flights_per_row * per_flight  # per iteration
    fitted = profile.iterations + 1
    ticks = vae_ticks + profile.iterations * agent_ticks
    ticks += rows * profile.eval_flights_per_row * per_flight + 2 * profile.eval_flights * fitted * per_flight
    ticks += len(profile.eval_reference) * profile.eval_flights * per_flight  # watched, once a run
    vae_fit = profile.vae.trainer
    vae_images = vae_ticks * (1.0 - vae_fit.val_fraction) * vae_fit.epochs
    if profile.retrain_vae or profile.finetune_vae_epochs:
        epochs = vae_fit.epochs if profile.retrain_vae else profile.finetune_vae_epochs
        vae_images += sum((vae_ticks + k * agent_ticks) * epochs for k in range(1, fitted))
    pol = profile.policy
    pilot = [demo_ticks + k * intervention_rate * agent_ticks for k in range(fitted)]
    policy_samples = sum(n * (1.0 - pol.trainer.val_fraction) for n in pilot) * pol.trainer.epochs
    return {
        "ticks": ticks,
        "vae_images": vae_images,
        "encoded_images": sum(pilot) if pol.precompute_latents else 0.0,
        "policy_samples": policy_samples * pol.model.ensemble,
        "policy_images": 0.0 if pol.precompute_latents else policy_samples,
    }


def estimate_loop(
    profile: DaggerProfile, rates: MeasuredRates, intervention_rate: float = 0.2
) -> dict[str, Any]:
    """Minutes of each stage of one loop of ``profile`` at ``rates``, and their total.

    A policy fit that does not precompute latents is counted at the encoder's rate for its
    forward pass plus the policy's rate (its backward pass through the frozen encoder is not
    counted, so that estimate is low).
    """
    work = loop_work(profile, intervention_rate)
    minutes = {
        "rollouts": work["ticks"] / rates.rollout_ticks_per_s / 60.0,
        "vae_fit": work["vae_images"] / rates.vae_images_per_s / 60.0,
        "policy_fits": (work["encoded_images"] + work["policy_images"]) / rates.vae_encode_images_per_s / 60.0
        + work["policy_samples"] / rates.policy_samples_per_s / 60.0,
    }
    return {
        "profile": profile.name,
        "work": {k: round(v) for k, v in work.items()},
        "minutes": {k: round(v, 1) for k, v in minutes.items()},
        "total_minutes": round(sum(minutes.values()), 1),
        "intervention_rate_assumed": intervention_rate,
        "epochs_are_upper_bounds": profile.vae.trainer.patience > 0 or profile.policy.trainer.patience > 0,
        "rates": vars(rates),
    }
