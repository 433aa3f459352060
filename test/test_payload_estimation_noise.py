"""Payload estimation never makes a noisy run worse than the plain controller on the same noise; the
observer's cold start keeps the noisy start within the targets.

The study's noise case (FFOPID, ``sine_20``, 1e-9 m^2 on the slider positions, velocity from the
disturbance observer) at 0 kg, on the PyBullet plant, cut to its first 0.3 s: the start, where
the cold observer's first samples once dragged the estimate to 1.5-2 kg on seeds 5 and 9
(docs/controllers.md). Paired: each seed's ``-pe`` run against the plain run of the same seed.
"""

from __future__ import annotations

from unittest import mock

import pytest

from pantograph_control.core.estimation import DisturbanceObserver
from pantograph_control.tools.study.plan import NOISE_VARIANCE_M2, Case
from pantograph_control.tools.study.runners import simulate_case

#: The seeds where the estimate moved at 0 kg, and one where it did not.
SEEDS = (0, 5, 9)
DURATION_S = 0.3
#: The study's rule at 0 kg: no worse than this times the plain controller on the same seed.
MAX_RATIO = 1.05


@pytest.mark.parametrize("seed", SEEDS)
def test_payload_estimation_at_0kg_is_no_worse_than_the_plain_controller_on_the_same_seed(seed):
    plain, estimating = (
        simulate_case(Case("ffopid", "sine_20", 0.0, NOISE_VARIANCE_M2, "kalman", payload_estimation=pe,
                           noise_seed=seed), duration_s=DURATION_S)
        for pe in (False, True))
    assert plain.record.status == estimating.record.status == "ok"
    assert estimating.record.duration_s == pytest.approx(DURATION_S)
    ratio = estimating.record.max_ee_error_m / plain.record.max_ee_error_m
    estimate = estimating.series["payload_estimate_kg"]
    assert ratio <= MAX_RATIO, (f"seed {seed}: {1e3 * estimating.record.max_ee_error_m:.3f} mm with the "
                                f"estimate vs {1e3 * plain.record.max_ee_error_m:.3f} mm plain "
                                f"(estimate up to {estimate.max():.2f} kg with no payload)")


def _max_error_mm(payload_kg, pe, seed, duration_s):
    output = simulate_case(Case("ffopid", "sine_20", payload_kg, NOISE_VARIANCE_M2, "kalman", payload_estimation=pe,
                                noise_seed=seed), duration_s=duration_s)
    assert output.record.status == "ok"
    return 1e3 * output.record.max_ee_error_m


#: Seeds whose first 40 ms were the plain controller's worst at 0 kg with the steady-state start.
NOISY_START_SEEDS = (3, 6)


@pytest.mark.parametrize("seed", NOISY_START_SEEDS)
def test_the_observers_cold_start_keeps_the_noisy_start_of_the_plain_controller_within_half_a_millimetre(seed):
    """0 kg, the first 50 ms: the cold-start gain against the steady-state gain from the first sample."""
    cold = _max_error_mm(0.0, False, seed, 0.05)
    with mock.patch.object(DisturbanceObserver, "_next_gain", lambda self: self.steady_gain):
        steady = _max_error_mm(0.0, False, seed, 0.05)
    assert cold < steady, (cold, steady)
    assert cold <= 0.5, f"seed {seed}: {cold:.3f} mm in the first 50 ms (steady-state start {steady:.3f})"


#: Seeds where payload estimation at 4 kg missed 1 mm in its first 0.2 s with the steady-state start.
SLOW_START_SEEDS = (6, 8)


@pytest.mark.parametrize("seed", SLOW_START_SEEDS)
def test_payload_estimation_at_4kg_stays_within_one_millimetre_through_the_start(seed):
    """4 kg, -pe, the first 0.3 s (after it every seed is below 0.4 mm): the study's target, 1.0 mm."""
    error = _max_error_mm(4.0, True, seed, DURATION_S)
    assert error <= 1.0, f"seed {seed}: {error:.3f} mm"
