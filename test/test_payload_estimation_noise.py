"""Payload estimation never makes a noisy run worse than the plain controller on the same noise.

The study's noise case (FFOPID, ``sine_20``, 1e-9 m^2 on the slider positions, velocity from the
disturbance observer) at 0 kg, on the PyBullet plant, cut to its first 0.3 s: the start, where
the cold observer's first samples once dragged the estimate to 1.5-2 kg on seeds 5 and 9
(docs/controllers.md). Paired: each seed's ``-pe`` run against the plain run of the same seed.
"""

from __future__ import annotations

import pytest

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
