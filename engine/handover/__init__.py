"""Tunnel handover. Jelaca et al.'s method: projection-profile signatures and their
shift-aligned correlation (``signatures``), gating and Hungarian assignment (``assignment``,
``--method jelaca``), the paper's comparison methods (``baselines``). Beyond the paper (the
default): timing and appearance as log-likelihood ratios learned online per camera pair
(``fused``; e.g. 23.4 s observed where 80 km/h over 500 m predicts 22.5 s is +1.99 nats at
sigma 0.04), the sliding-window online matcher (``online``) and folder/batch runs (``batch``)."""

from .assignment import Gate, assign, handover_dir, load_handover_dir
from .batch import fused_handover, handover_folder
from .fused import Limits, PairModel
from .online import PairMatcher, Sighting
from .signatures import compute_signatures, correlation_matrix, match_vehicles, vehicle_scores

__all__ = [
    "Gate",
    "assign",
    "handover_dir",
    "load_handover_dir",
    "compute_signatures",
    "correlation_matrix",
    "match_vehicles",
    "vehicle_scores",
    "Limits",
    "PairModel",
    "PairMatcher",
    "Sighting",
    "fused_handover",
    "handover_folder",
]
