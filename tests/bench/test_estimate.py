"""The loop estimate counts a profile's work by hand and divides it by the measured rates."""

from __future__ import annotations

import dataclasses

import pytest

from orchardnav.bench.estimate import MeasuredRates, estimate_loop, loop_work, ticks_per_flight
from orchardnav.errors import OrchardNavError
from orchardnav.imitation.profile import get_profile

RATES = MeasuredRates(vae_images_per_s=100.0, vae_encode_images_per_s=400.0, policy_samples_per_s=2000.0,
                      rollout_ticks_per_s=60.0)


def test_a_flight_is_its_row_at_its_speed():
    paper = get_profile("paper")
    assert ticks_per_flight(paper) == pytest.approx(73.15 / 0.6 * 30.0)  # the mixed preset's rows
    quick = get_profile("quick")
    assert ticks_per_flight(quick) == pytest.approx(20.0 / 0.6 * 30.0)


def test_paper_loop_counted_by_hand():
    paper = get_profile("paper")
    per = 73.15 / 0.6 * 30.0
    work = loop_work(paper, intervention_rate=0.25)
    # 6 rows × (1 demonstration + 4 VAE flights), then 3 iterations × 6 agent flights, and 6
    # final evaluation flights (one per row)
    assert work["ticks"] == pytest.approx((30 + 18 + 6) * per)
    assert work["vae_images"] == pytest.approx(30 * per * 0.9 * 200)  # 10 % held out, 200 epochs
    pilot = [6 * per + k * 0.25 * 6 * per for k in range(4)]
    assert work["encoded_images"] == pytest.approx(sum(pilot))
    assert work["policy_samples"] == pytest.approx(sum(pilot) * 0.9 * 200)


def test_quick_loop_counted_by_hand():
    per = 20.0 / 0.6 * 30.0
    work = loop_work(get_profile("quick"))
    # 6 rows × (1 demonstration + 4 VAE flights), 3 iterations × 6 agent flights, 6 final
    # flights, 8 evaluation flights × 2 (watched, alone) × 4 policies, 8 fly-straight flights
    assert work["ticks"] == pytest.approx((30 + 18 + 6 + 64 + 8) * per)
    assert work["vae_images"] == pytest.approx(30 * per * 0.9 * 5)


def test_labelled_vae_flights_are_counted_as_demonstrations():
    per = 20.0 / 0.6 * 30.0
    quick = get_profile("quick")
    off = loop_work(dataclasses.replace(quick, label_vae_flights=False), intervention_rate=0.0)
    on = loop_work(dataclasses.replace(quick, label_vae_flights=True), intervention_rate=0.0)
    # 6 demonstrations, and labelled the 24 VAE-only flights too
    assert off["encoded_images"] == pytest.approx(4 * 6 * per)
    assert on["encoded_images"] == pytest.approx(4 * 30 * per)


def test_minutes_are_work_over_rates():
    quick = get_profile("quick")
    work = loop_work(quick)
    est = estimate_loop(quick, RATES)
    assert est["minutes"]["rollouts"] == pytest.approx(work["ticks"] / 60.0 / 60.0, abs=0.05)
    assert est["minutes"]["vae_fit"] == pytest.approx(work["vae_images"] / 100.0 / 60.0, abs=0.05)
    assert est["total_minutes"] == pytest.approx(sum(est["minutes"].values()), abs=0.15)
    faster = estimate_loop(quick, dataclasses.replace(RATES, vae_images_per_s=200.0))
    assert faster["minutes"]["vae_fit"] == pytest.approx(est["minutes"]["vae_fit"] / 2, abs=0.1)


def test_bad_rates_and_inputs_are_refused():
    with pytest.raises(OrchardNavError, match="vae_images_per_s"):
        dataclasses.replace(RATES, vae_images_per_s=0.0)
    with pytest.raises(OrchardNavError, match="policy_latents_samples_per_s"):
        MeasuredRates.from_bench({"vae_images_per_s": 1, "vae_encode_images_per_s": 1}, {"ticks_per_s": 1})
    with pytest.raises(OrchardNavError, match="intervention_rate"):
        loop_work(get_profile("quick"), intervention_rate=1.5)
    with pytest.raises(OrchardNavError, match="ross2013"):
        loop_work(dataclasses.replace(get_profile("quick"), controller="ross2013"))
