"""ASGI middleware around every request: unexpected errors answered once and cleanly, the Host
header checked, and ``X-Content-Type-Options: nosniff`` on every answer.

*Unexpected errors.* Starlette's own last-resort handler answers 500 and then re-raises, so
the server logs the traceback a second time and drops the keep-alive connection (the next
request on it fails). ``UnexpectedErrors`` answers ``{"detail": sentence}`` with 500, logs the
traceback once, and lets the connection serve the next request.

*Trusted hosts.* A page on another origin can reach a server on 127.0.0.1 through DNS
rebinding (its own name, re-pointed at 127.0.0.1); the browser then sends that name as Host.
``TrustedHosts`` answers 400 to any Host not in the allowed list (``VMATCH_ALLOWED_HOSTS``;
by default the loopback names when no API key is set, any host when one is). Worked example:
allowed ``["localhost", "127.0.0.1"]``: ``Host: localhost:8000`` passes, ``Host: evil.example``
gets 400 "Host 'evil.example' is not served here ...".
"""

from __future__ import annotations

import json
import logging

from app.core.limits import BodyTooLarge

log = logging.getLogger("vmatch.api")
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1", "[::1]")


async def _send_json(send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"x-content-type-options", b"nosniff"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class UnexpectedErrors:
    """Innermost middleware: an exception nothing else handled becomes one logged 500."""

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracking_send(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, tracking_send)
        except BodyTooLarge:
            raise  # the body cap (outermost) answers 413
        except Exception:
            log.exception("unexpected error on %s %s", scope.get("method"), scope.get("path"))
            if not started:
                await _send_json(
                    send, 500, "The server hit an unexpected error; it is logged and the server keeps running."
                )


def host_of(headers) -> str:
    """The Host header's name without the port (``[::1]:8000`` -> ``[::1]``), lower case."""
    for key, value in headers:
        if key == b"host":
            host = value.decode("latin-1").strip().lower()
            if host.startswith("["):
                return host[: host.find("]") + 1] if "]" in host else host
            return host.rsplit(":", 1)[0] if host.count(":") == 1 else host
    return ""


class TrustedHosts:
    """Refuse requests whose Host is not allowed (``["*"]`` allows all); add nosniff to answers."""

    def __init__(self, app, allowed: list[str]) -> None:
        self.app = app
        self.allowed = {h.strip().lower() for h in allowed if h.strip()}
        self.any = "*" in self.allowed

    def _ok(self, host: str) -> bool:
        if self.any or host in self.allowed:
            return True
        return any(p.startswith("*.") and host.endswith(p[1:]) for p in self.allowed)

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        host = host_of(scope.get("headers", []))
        if not self._ok(host):
            shown = host if len(host) <= 60 else host[:60] + "..."
            await _send_json(
                send,
                400,
                f"Host {shown!r} is not served here; the server answers to "
                f"{', '.join(sorted(self.allowed))} (set VMATCH_ALLOWED_HOSTS).",
            )
            return

        async def nosniff_send(message):
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                if not any(k.lower() == b"x-content-type-options" for k, _ in headers):
                    headers.append((b"x-content-type-options", b"nosniff"))
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, nosniff_send)
