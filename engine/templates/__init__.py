"""The vehicle templates: five procedural built-ins (``builtin_shapes`` on ``loft``) and the
user's own from mesh files (``mesh_files``), listed by ``registry``."""

from .builtin_shapes import CATEGORIES
from .registry import get_template, list_templates

__all__ = ["CATEGORIES", "get_template", "list_templates"]
