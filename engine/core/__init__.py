"""The conventions everything else builds on: camera and pose maths, part-labelled meshes,
images in memory, error classes and the spherical-harmonic basis."""

from .camera import Intrinsics, Pose, look_at, project
from .errors import InputError, NotFoundError, NoVehicleFound, RendererUnavailable, VmatchError
from .imageio import channels_of, decode_image, encode_png, read_image, write_png
from .mesh import PART_BODY, PART_LIGHT, PART_NAMES, PART_WHEEL, PART_WINDOW, LabeledMesh, Template
from .sh import sh_basis, sh_from_light, shading

__all__ = [
    "Intrinsics",
    "Pose",
    "look_at",
    "project",
    "InputError",
    "NotFoundError",
    "NoVehicleFound",
    "RendererUnavailable",
    "VmatchError",
    "channels_of",
    "decode_image",
    "encode_png",
    "read_image",
    "write_png",
    "PART_BODY",
    "PART_LIGHT",
    "PART_NAMES",
    "PART_WHEEL",
    "PART_WINDOW",
    "LabeledMesh",
    "Template",
    "sh_basis",
    "sh_from_light",
    "shading",
]
