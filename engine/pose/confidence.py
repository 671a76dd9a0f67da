"""How far a fitted pose can be trusted: ``confidence`` in [0, 1], calibrated so that among
fits of confidence c about a fraction c has the azimuth within 20 deg of the truth.

Evidence (both from ``engine.pose.choice.joint_choice``, work-frame px): the winner's
``choice_cost`` (robust edge distance x shading factor: how well anything fits) and the
*margin*, the rival's cost over the winner's (the best answer more than 20 deg away in
azimuth - a front/rear or mirror flip, another view: how clearly the winner beat the other
answers; no rival judged counts as MAX_MARGIN). The model is a logistic in their logarithms,

    confidence = 1 / (1 + exp(-(A + B ln cost + C ln min(margin, MAX_MARGIN))))

fitted once by maximum likelihood (``bench/bench_confidence.py``) on the development sets that
are not ours - apollo-dev/pose and cycles-dev/galleries with their boxes, in jittered boxes
and without one (labels: azimuth within 20 deg) - and checked on held-out halves (below).
Worked number: cost 2.0 px with margin 1.30 gives z = 4.869 - 4.416 ln 2 + 8.618 ln 1.3 =
4.869 - 3.061 + 2.261 = 4.069, confidence 0.983; the same cost with a rival only 5 % behind
(margin 1.05) gives z = 2.229, 0.903; cost 3.0 px and margin 1.05: z = 0.438, 0.608.
"""

from __future__ import annotations

import math

MAX_MARGIN = 3.0  # a rival three times worse is no rival: margins are capped here
# Calibration (bench/bench_confidence.py on bench_real_fit's rows: apollo-dev/pose and
# cycles-dev/galleries, each with boxes, in 5 jittered boxes and without a box; 560 fits, 69 %
# within 20 deg). In-sample ECE 0.025 (bins 0.2 wide: 0.31 -> 0.36 right, 0.51 -> 0.46, 0.70 ->
# 0.68, 0.93 -> 0.93); fitted on half the images and judged on the other half, ECE 0.13 both
# ways (the two halves' right rates differ, 77 % and 62 %), and the top bin holds: confidence
# >= 0.8 was right 90-96 % of the time.
A, B, C = 4.869, -4.416, 8.618


def confidence_features(choice_cost: float, rival_cost: float) -> tuple[float, float]:
    """(ln cost, ln min(margin, MAX_MARGIN)): what the logistic weighs (no rival: MAX_MARGIN)."""
    margin = rival_cost / choice_cost if math.isfinite(rival_cost) else MAX_MARGIN
    return math.log(choice_cost), math.log(min(max(margin, 1e-3), MAX_MARGIN))


def fit_confidence(choice_cost: float, rival_cost: float) -> float:
    """Calibrated probability that the azimuth is within 20 deg (see the module docstring)."""
    if not math.isfinite(choice_cost) or choice_cost <= 0:
        return 0.0
    log_cost, log_margin = confidence_features(choice_cost, rival_cost)
    return float(1.0 / (1.0 + math.exp(-(A + B * log_cost + C * log_margin))))
