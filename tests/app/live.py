"""Helpers to run the service for real: uvicorn in a thread, or ``vmatch serve`` in a subprocess."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ThreadServer:
    """uvicorn serving ``app`` on 127.0.0.1 in a background thread (context manager)."""

    def __init__(self, app) -> None:
        import uvicorn

        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.server = uvicorn.Server(
            uvicorn.Config(app, host="127.0.0.1", port=self.port, log_level="warning", timeout_graceful_shutdown=5)
        )
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> ThreadServer:
        self.thread.start()
        t_end = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > t_end or not self.thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.05)
        return self

    def __exit__(self, *exc) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=15)


def start_serve(
    data_dir: Path, port: int, extra_env: dict | None = None, log_path: Path | None = None
) -> subprocess.Popen:
    """``vmatch serve`` in a fresh process (nothing forked from this one) on ``data_dir``. Its
    output goes to a pipe (read it with ``communicate``), or to ``log_path`` for a long run
    (a pipe nobody reads fills at 64 kB and then blocks the server)."""
    env = {**os.environ, "VMATCH_DATA_DIR": str(data_dir), "VMATCH_DATABASE_URL": "", **(extra_env or {})}
    env.pop("VMATCH_API_KEY", None)
    out = open(log_path, "ab") if log_path else subprocess.PIPE
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "app", "serve", "--port", str(port), "--log-level", "warning"],
            cwd=ROOT,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    finally:
        if log_path:
            out.close()
    url = f"http://127.0.0.1:{port}"
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end:
        if proc.poll() is not None:
            text = proc.stdout.read().decode() if proc.stdout else Path(log_path).read_text()
            raise RuntimeError(f"vmatch serve exited: {text[-2000:]}")
        try:
            if httpx.get(f"{url}/healthz", timeout=2).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    proc.kill()
    raise RuntimeError("vmatch serve did not answer /healthz within 60 s")


def start_worker(env: dict, name: str, log_path: Path | None = None) -> subprocess.Popen:
    """``vmatch worker`` in a fresh process; ``env`` adds the VMATCH_* settings (backend, broker,
    database). Its output goes to ``log_path`` (read it when a test fails) or is dropped."""
    full = {**os.environ, "VMATCH_JOB_BACKEND": "celery", **env}
    out = open(log_path, "ab") if log_path else subprocess.DEVNULL
    try:
        return subprocess.Popen(
            [sys.executable, "-m", "app", "worker", "--name", name, "--log-level", "warning"],
            cwd=ROOT,
            env=full,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    finally:
        if log_path:
            out.close()
