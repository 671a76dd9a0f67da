"""Stage-wise progress of a long request, with an estimate of the time left.

A client that wants to follow a synchronous request (``POST /v1/match``, ``/v1/fit``,
``/v1/recognize``, an enrolment) sends ``X-Progress-Id: <token>`` (8-64 letters, digits, ``-``
or ``_``; ``PROGRESS_ID``) and polls ``GET /v1/progress/{token}`` while it waits
(app.api.routes.progress, which also holds the middleware that opens a ``Tracker`` for the
request and makes it current). The services mark where they are with ``stage(key)``; without a
current tracker every call here does nothing, so the CLI, the benches and the job workers of
another process run unchanged.

Conventions:

- A request's ``kind`` names its plan (``PLANS``): the stages it goes through in order, each a
  ``(key, label)``. ``stage(key)`` enters the next planned stage with that key after the one
  entered last (stages in between count as done, skipped: the two-stage recognition skips
  ``load`` and ``views``); a key not ahead in the plan is ignored. A stage ends when the next
  begins, when its ``with`` block ends, or when the request ends. A gap with no stage running
  (the request waiting for a free fit slot, app.services.fit_gate) is not timed.
- Times are milliseconds. Every stage that ended normally adds its duration to a running median
  (the last ``WINDOW`` = 31 durations) under ``(kind, key)`` and under ``key`` alone; the
  estimate of a stage is the first of those two medians that exists, else ``DEFAULT_MS[key]``.
- ``eta_ms`` = what the running stage has left (its estimate minus its elapsed time, at least
  0) + the estimates of the stages after it. Worked number: a match in its reference fit
  (estimate 12 000 ms, 4 000 ms elapsed) with views 3 000, target fit 12 000, views 3 000,
  compare 1 500 and previews 1 500 still to come: eta_ms = 8 000 + 21 000 = 29 000.
- Bounded: at most ``MAX_ENTRIES`` (512) trackers; a finished one is kept ``KEEP_S`` (300 s)
  for a late poll. A new one beyond the bound evicts the expired ones, then the one updated
  longest ago, so hostile ids cost memory of 512 small entries at most.

An enrolment of several images runs as a job (app.services.enrollment): its request hands the
tracker over (``hand_over``) so the job thread goes on updating it (``attached``), and the
tracker ends with the job, not with the 202 answer. A queue worker of another process has no
tracker: its clients follow ``GET /v1/jobs/{id}`` (done of total).
"""

from __future__ import annotations

import re
import statistics
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar

PROGRESS_ID = re.compile(r"[A-Za-z0-9_-]{8,64}")
PROGRESS_HEADER = "x-progress-id"
MAX_ENTRIES = 512
KEEP_S = 300.0
WINDOW = 31

# The estimate of a stage before this server measured one (ms): an apollo-dev street image
# (640 x 480) fitted without a box, under load on the 2-core development machine (fit 2.2-3.4 s,
# the shared template views 2.7 s, the match's comparison 0.45 s, its previews 0.2 s), rounded
# up; a first guess, replaced by the running medians as this server's requests finish.
DEFAULT_MS = {
    "decode": 100.0,
    "fit": 4_000.0,
    "views": 3_000.0,
    "compare": 800.0,
    "previews": 500.0,
    "load": 300.0,
    "rank": 1_000.0,
    "store": 300.0,
}

_FIT = "pose search, paint and light"
_VIEWS = "the other car templates"
PLANS: dict[str, tuple[tuple[str, str], ...]] = {
    "fit": (
        ("decode", "reading the image"),
        ("fit", f"fitting the image: {_FIT}"),  # POST /v1/fit answers no template views
        ("previews", "drawing the overlay and the re-render"),
    ),
    "match": (
        ("decode", "reading the reference"),
        ("decode", "reading the target"),
        ("fit", f"fitting the reference: {_FIT}"),
        ("views", f"fitting the reference: {_VIEWS}"),
        ("fit", f"fitting the target: {_FIT}"),
        ("views", f"fitting the target: {_VIEWS}"),
        ("compare", "relighting the reference and comparing"),
        ("previews", "drawing the previews"),
    ),
    "recognize": (
        ("decode", "reading the probe"),
        ("fit", f"fitting the probe: {_FIT}"),
        ("load", "reading the enrolled fits"),
        ("views", f"fitting the probe: {_VIEWS}"),
        ("rank", "comparing with every enrolled image"),
        ("previews", "relighting the best galleries"),
    ),
}
_ENROL_IMAGE = (("decode", "reading"), ("fit", _FIT), ("views", _VIEWS), ("store", "storing"))


def plan_for(kind: str, images: int = 1) -> tuple[tuple[str, str], ...]:
    """The stages of ``kind``; an enrolment ("enrol") has four per image, labelled "image i of n".

    >>> [k for k, _ in plan_for("enrol", 2)][:5], plan_for("enrol", 2)[5][1]
    (['decode', 'fit', 'views', 'store', 'decode'], 'image 2 of 2: pose search, paint and light')
    """
    if kind == "enrol":
        n = max(1, images)
        return tuple(
            (key, f"image {i + 1} of {n}: {label}" if n > 1 else f"enrolling the image: {label}")
            for i in range(n)
            for key, label in _ENROL_IMAGE
        )
    return PLANS[kind]


class Medians:
    """Running medians of stage durations (ms), per ``(kind, key)`` and per ``key``; the set of
    keys is the plans' (a few dozen), each holding at most ``WINDOW`` numbers."""

    def __init__(self) -> None:
        self._seen: dict[tuple[str, str] | str, deque] = {}

    def add(self, kind: str, key: str, ms: float) -> None:
        for k in ((kind, key), key):
            self._seen.setdefault(k, deque(maxlen=WINDOW)).append(float(ms))

    def estimate(self, kind: str, key: str) -> tuple[float, bool]:
        """(estimate ms, measured on this server?)."""
        for k in ((kind, key), key):
            if self._seen.get(k):
                return statistics.median(self._seen[k]), True
        return DEFAULT_MS.get(key, 1_000.0), False


class Tracker:
    """One request's progress (module docstring). Methods are called by the request's thread
    (or its job's), ``snapshot`` by a poll's: the store's lock guards both."""

    def __init__(self, store: ProgressStore, pid: str) -> None:
        self.store, self.id = store, pid
        self.kind: str | None = None
        self.plan: tuple[tuple[str, str], ...] = ()
        self.pos = -1  # the plan entry entered last
        self.active = False  # a stage is running (not a gap)
        self.t0 = self.t_stage = self.updated = time.monotonic()
        self.t_end: float | None = None
        self.state = "running"
        self.handed_over = False

    def begin(self, kind: str, images: int = 1) -> None:
        """Name the plan; a later call replaces it until the first stage is entered."""
        with self.store.lock:
            if self.pos < 0:
                self.kind, self.plan = kind, plan_for(kind, images)
                self.updated = time.monotonic()

    def enter(self, key: str) -> bool:
        """Enter the next planned stage ``key`` (ending the running one); False if none is ahead."""
        with self.store.lock:
            ahead = [i for i in range(self.pos + 1, len(self.plan)) if self.plan[i][0] == key]
            if not ahead or self.state != "running":
                return False
            self._close(time.monotonic())
            self.pos, self.active = ahead[0], True
            self.t_stage = self.updated = time.monotonic()
            return True

    def leave(self) -> None:
        with self.store.lock:
            self._close(time.monotonic())

    def _close(self, now: float) -> None:
        if self.active and self.kind is not None:
            self.store.medians.add(self.kind, self.plan[self.pos][0], 1e3 * (now - self.t_stage))
        self.active = False
        self.updated = now

    def finish(self, ok: bool = True) -> None:
        """The request (or its job) ended: ``ok`` records the running stage's time."""
        with self.store.lock:
            if self.state != "running":
                return
            if ok:
                self._close(time.monotonic())
            self.active = False
            self.state = "done" if ok else "failed"
            self.updated = self.t_end = time.monotonic()

    def snapshot(self) -> dict:
        """The answer of ``GET /v1/progress/{id}`` (app.api.routes.progress.ProgressOut)."""
        with self.store.lock:
            now = time.monotonic()
            est = self.store.medians.estimate
            measured = True
            left = 0.0
            for i in range(max(self.pos, 0) if self.active else self.pos + 1, len(self.plan)):
                ms, m = est(self.kind, self.plan[i][0])
                measured &= m
                if i == self.pos and self.active:
                    ms = max(0.0, ms - 1e3 * (now - self.t_stage))
                left += ms
            running = self.state == "running"
            nxt = self.pos if self.active else self.pos + 1
            if not running:
                stage, label = self.state, {"done": "done", "failed": "stopped on an error"}[self.state]
            elif self.kind is None or (self.pos < 0 and not self.handed_over):
                stage, label = "upload", "receiving the upload"
            elif self.pos < 0:
                stage, label = "queued", "waiting for the enrolment job to start"
            elif nxt >= len(self.plan):
                stage, label = "answer", "writing the answer"
            elif not self.active and self.plan[nxt][0] == "fit" and self.pos >= 0:
                stage, label = "queued", "waiting for a free fitting slot (other requests go first)"
            else:
                stage, label = self.plan[nxt][0], self.plan[nxt][1]
            return {
                "id": self.id,
                "kind": self.kind,
                "state": self.state,
                "stage": stage,
                "label": label,
                "stages_done": len(self.plan) if not running else max(0, nxt),
                "stages_total": len(self.plan),
                "elapsed_ms": round(1e3 * ((self.t_end or now) - self.t0)),
                "stage_elapsed_ms": round(1e3 * (now - self.t_stage)) if self.active and running else 0,
                "eta_ms": round(left) if running and self.kind is not None else (0 if not running else None),
                "measured": measured,
            }


class ProgressStore:
    """The trackers of one server process (bounded; module docstring)."""

    def __init__(self, max_entries: int = MAX_ENTRIES, keep_s: float = KEEP_S) -> None:
        self.lock = threading.RLock()
        self.medians = Medians()
        self.max_entries, self.keep_s = max_entries, keep_s
        self._items: OrderedDict[str, Tracker] = OrderedDict()
        self._jobs: OrderedDict[str, Tracker] = OrderedDict()

    def open(self, pid: str) -> Tracker | None:
        """A new tracker for ``pid`` (checked against PROGRESS_ID), or None when that id is in use
        by a request still running (the caller answers 409)."""
        if not PROGRESS_ID.fullmatch(pid):
            raise ValueError(pid)
        with self.lock:
            self._expire()
            old = self._items.get(pid)
            if old is not None and old.state == "running":
                return None
            self._items.pop(pid, None)
            while len(self._items) >= self.max_entries:
                oldest = min(self._items.values(), key=lambda t: t.updated)
                del self._items[oldest.id]
            t = self._items[pid] = Tracker(self, pid)
            return t

    def get(self, pid: str) -> Tracker | None:
        with self.lock:
            self._expire()
            return self._items.get(pid)

    def __len__(self) -> int:
        with self.lock:
            self._expire()
            return len(self._items)

    def _expire(self) -> None:
        now = time.monotonic()
        for pid in [p for p, t in self._items.items() if t.state != "running" and now - t.updated > self.keep_s]:
            del self._items[pid]

    def hand_over(self, job_id: str, tracker: Tracker) -> None:
        """Keep ``tracker`` for the job ``job_id`` (``take_job`` gets it in the job's thread)."""
        with self.lock:
            tracker.handed_over = True
            self._jobs[job_id] = tracker
            while len(self._jobs) > self.max_entries:
                self._jobs.popitem(last=False)[1].finish(ok=False)

    def take_job(self, job_id: str) -> Tracker | None:
        with self.lock:
            return self._jobs.pop(job_id, None)


_current: ContextVar[Tracker | None] = ContextVar("vmatch_progress", default=None)


def current() -> Tracker | None:
    """The tracker of the request this code runs for, or None."""
    return _current.get()


@contextmanager
def attached(tracker: Tracker | None, job: bool = False, succeeded=None) -> Iterator[Tracker | None]:
    """Make ``tracker`` current inside the block; it finishes with the block, ok unless the
    block raised or ``succeeded()`` (asked at the end) says False. A request's tracker handed
    over to a job is left running (``job`` True: the job's block, which always finishes it)."""
    token = _current.set(tracker)
    ok = False
    try:
        yield tracker
        ok = True
    finally:
        _current.reset(token)
        if tracker is not None and (job or not tracker.handed_over):
            tracker.finish(ok and (succeeded is None or succeeded()))


def begin(kind: str, images: int = 1) -> None:
    """Name the current request's plan (``PLANS``; "enrol" with its number of images)."""
    t = _current.get()
    if t is not None:
        t.begin(kind, images)


class _Stage:
    """What ``stage`` returns: usable as a statement (the stage ends when the next begins) or as
    a ``with`` block (it ends with the block)."""

    def __init__(self, tracker: Tracker | None, entered: bool) -> None:
        self.tracker, self.entered = tracker, entered

    def __enter__(self) -> _Stage:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self.tracker is not None and self.entered and exc_type is None:
            self.tracker.leave()


def stage(key: str) -> _Stage:
    """Enter the current request's next planned stage ``key`` (module docstring)."""
    t = _current.get()
    return _Stage(t, t.enter(key) if t is not None else False)


def hand_over(services, job_id: str) -> None:
    """Hand the current request's tracker to the job it started (app.services.enrollment)."""
    t, store = _current.get(), getattr(services, "progress", None)
    if t is not None and store is not None:
        store.hand_over(job_id, t)


def job_tracker(services, job_id: str) -> Tracker | None:
    """The tracker ``hand_over`` kept for ``job_id`` (None in another process, or for services
    without a progress store)."""
    store = getattr(services, "progress", None)
    return store.take_job(job_id) if store is not None else None
