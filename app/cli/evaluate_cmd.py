"""``vmatch evaluate recognition|verification|handover DIR [--out REPORT_DIR]``: the experiments.

Each experiment lives in its own module (``app.cli.evaluate_recognition``,
``app.cli.evaluate_verification`` and ``app.cli.evaluate_handover``), each exposing ``register(subparsers)``
for its sub-command.
"""

from __future__ import annotations

import importlib

_EXPERIMENTS = ("app.cli.evaluate_recognition", "app.cli.evaluate_verification", "app.cli.evaluate_handover")


def register(sub) -> None:
    p = sub.add_parser("evaluate", help="run the papers' experiments on a folder and write a report")
    exp = p.add_subparsers(dest="experiment", required=True, parser_class=type(p))
    for name in _EXPERIMENTS:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        mod.register(exp)
