"""Synthetic data from our own templates: one image (``synth``), random pose cases
(``pose_cases``), gallery sets in Hou et al.'s protocol (``galleries``) and a two-camera
tunnel in the handover layout (``tunnel``) and a camera chain's detection stream
(``tunnel_stream``: 20 cameras at 1 vehicle/s give 20 detections/s). A smoke test only: accuracy counts on data that
is not ours."""

from .galleries import simulate_gallery_set
from .pose_cases import PoseCase, angle_error_deg, random_case
from .synth import SynthImage, render_image
from .tunnel import cached_tunnel, simulate_tunnel
from .tunnel_stream import simulate_chain

__all__ = [
    "simulate_gallery_set",
    "PoseCase",
    "angle_error_deg",
    "random_case",
    "SynthImage",
    "render_image",
    "cached_tunnel",
    "simulate_tunnel",
    "simulate_chain",
]
