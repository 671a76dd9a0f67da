"""The ``vmatch`` command line.

Each command group lives in its own module exposing ``register(subparsers)``; the handler it
sets with ``set_defaults(func=...)`` takes the parsed args and returns a JSON-able object
(printed on stdout) or None. User mistakes raise ``engine.core.errors.VmatchError`` (or
``CliError``) and become one line on stderr with exit code 2 - never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

import app.core.config  # noqa: F401  (first: it caps OpenCV's decoder before cv2 is imported)
from engine.core.errors import VmatchError

# Command modules, in help order. Each owns its commands (see module docstrings).
_COMMAND_MODULES = (
    "app.cli.serve_cmd",
    "app.cli.worker_cmd",
    "app.cli.models_cmd",
    "app.cli.render_cmd",
    "app.cli.fit_cmd",
    "app.cli.signature_cmd",
    "app.cli.evaluate_cmd",
)


class CliError(VmatchError):
    """A command-line usage error with a one-line message."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, as for every other user mistake
        raise CliError(f"{self.prog}: {message}")


def parse_methods(text: str, known, command: str) -> list[str]:
    """Split a comma-separated ``--methods`` value and check every name against ``known``."""
    methods = [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in methods if m not in known]
    if bad or not methods:
        raise CliError(
            f"vmatch {command}: unknown method(s) {', '.join(bad) or '(none)'}; choose from {', '.join(known)}"
        )
    return methods


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="vmatch", description="Vehicle matching and recognition.")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, required=True)
    for name in _COMMAND_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # a command module not written yet in this checkout
                continue
            raise
        mod.register(sub)
    return parser


def emit(obj) -> None:
    """Print a command's JSON answer on stdout."""
    json.dump(obj, sys.stdout, indent=2)
    sys.stdout.write("\n")
    sys.stdout.flush()


def configure_engine_from_settings() -> None:
    """Hand the engine the folders the settings name (``VMATCH_TEMPLATES_DIR``,
    ``VMATCH_CACHE_DIR``; app.core.config.configure_engine). Only these two are read here, so
    every command still reports its own bad settings in its own words (serve, worker)."""
    from pydantic_settings import BaseSettings, SettingsConfigDict

    from app.core.config import configure_engine

    class EngineFolders(BaseSettings):
        model_config = SettingsConfigDict(env_prefix="VMATCH_", extra="ignore")
        templates_dir: str | None = None
        cache_dir: str | None = None

    configure_engine(EngineFolders())  # type: ignore[arg-type]  (the two fields it reads)


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        configure_engine_from_settings()
        result = args.func(args)
        if result is not None:
            emit(result)
        return 0
    except VmatchError as exc:
        from app.core.errors import bounded

        print(f"vmatch: error: {bounded(str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vmatch: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
