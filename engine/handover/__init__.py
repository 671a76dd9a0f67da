"""Jelaca et al.'s real-time tunnel handover: projection-profile signatures and their
shift-aligned correlation (``signatures``), gating and Hungarian assignment
(``assignment``), and the paper's comparison methods (``baselines``)."""

from .assignment import Gate, assign, handover_dir, load_handover_dir
from .signatures import compute_signatures, correlation_matrix, match_vehicles, vehicle_scores

__all__ = ["Gate", "assign", "handover_dir", "load_handover_dir", "compute_signatures", "correlation_matrix",
           "match_vehicles", "vehicle_scores"]
