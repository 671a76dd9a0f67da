"""Errors the engine raises for bad input; the CLI and the API turn them into one-line messages."""


class VmatchError(Exception):
    """Base class of every error caused by the caller's input or environment (never a bug).

    The message is one sentence a user understands; the CLI prints it, the API answers 4xx.
    """


class InputError(VmatchError, ValueError):
    """The caller's input is malformed or out of range (image, pose JSON, bbox, model id ...)."""


class NotFoundError(VmatchError, LookupError):
    """A named thing (model id, gallery, image) does not exist."""


class NoVehicleFound(InputError):
    """The image holds nothing that fits any vehicle template."""


class RendererUnavailable(VmatchError, RuntimeError):
    """Headless OpenGL (EGL + Mesa) cannot be started on this machine."""
