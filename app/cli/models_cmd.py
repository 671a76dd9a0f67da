"""``vmatch models``: the templates as JSON (built-ins, then ``$VMATCH_TEMPLATES_DIR``'s).

Each record is ``Template.describe()``: id, category, triangles (render mesh),
search_triangles, dimensions_m [length, width, height] and source.
"""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("models", help="list the vehicle templates as JSON")
    p.set_defaults(func=run)


def run(args) -> list[dict]:
    from engine.templates.registry import list_templates

    return [t.describe() for t in list_templates()]
