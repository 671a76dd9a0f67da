"""``vmatch serve [--host 127.0.0.1] [--port 8000]``: the web service and viewer.

Binds 127.0.0.1 by default (reachable from this machine only); ``--host 0.0.0.0`` exposes it,
best together with ``VMATCH_API_KEY``. Settings come from ``VMATCH_*`` variables
(see docs/SERVICE.md); ``--data-dir`` is a shortcut for ``VMATCH_DATA_DIR``.
"""

from __future__ import annotations

import os


def register(sub) -> None:
    # Imported before any command module loads cv2: OpenCV's decode cap follows our setting.
    from app.core.config import cap_decoder_pixels

    cap_decoder_pixels()
    p = sub.add_parser("serve", help="run the web service and viewer (SQLite under ./vmatch-data by default)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000)")
    p.add_argument("--data-dir", default=None, help="folder for the database and previews (VMATCH_DATA_DIR)")
    p.add_argument("--log-level", default="info", choices=("critical", "error", "warning", "info", "debug"))
    p.set_defaults(func=run)


def run(args) -> None:
    from app.cli import CliError

    if not 0 < args.port < 65536:
        raise CliError("vmatch serve: --port must lie between 1 and 65535")
    if args.data_dir:
        os.environ["VMATCH_DATA_DIR"] = args.data_dir
    from app.core.config import Settings

    settings = Settings()
    import uvicorn

    from app.main import create_app

    uvicorn.run(
        create_app(settings), host=args.host, port=args.port, log_level=args.log_level, timeout_graceful_shutdown=5
    )
    return None
