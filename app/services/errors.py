"""Errors the service adds to the engine's (all are VmatchError: a 4xx with one sentence)."""

from engine.core.errors import InputError


class ConflictError(InputError):
    """The request clashes with what is stored (e.g. a gallery name already taken) -> 409."""
