"""The fit gate: at most ``workers`` at once, arrival order, 503 with Retry-After past the
queue, and a request that waits answers as soon as its turn comes."""

from __future__ import annotations

import threading
import time

import pytest
from fastapi.testclient import TestClient

from app.services.fit_gate import FitGate, ServiceBusy
from tests.app.conftest import known_pose_fields


def hold_the_slot(gate: FitGate) -> tuple[threading.Thread, threading.Event]:
    """A thread holding one slot until the returned event is set (started, slot taken)."""
    inside, release = threading.Event(), threading.Event()

    def hold():
        with gate.slot():
            inside.set()
            release.wait(5)

    th = threading.Thread(target=hold)
    th.start()
    assert inside.wait(5)
    return th, release


def start(fn, *args) -> threading.Thread:
    th = threading.Thread(target=fn, args=args)
    th.start()
    return th


def wait_until(cond) -> None:
    while not cond():
        time.sleep(0.002)


# --- smoke ----------------------------------------------------------------------------------


def test_one_caller_goes_straight_through():
    gate = FitGate(2, 4)
    with gate.slot() as waited:
        assert waited < 0.05 and gate.running == 1
    assert gate.running == 0


# --- exception ------------------------------------------------------------------------------


def test_past_the_queue_depth_callers_are_told_to_come_back():
    gate = FitGate(1, 1)
    a, release = hold_the_slot(gate)

    def wait_in_line():
        with gate.slot():
            pass

    b = start(wait_in_line)
    wait_until(lambda: gate.waiting >= 1)
    with pytest.raises(ServiceBusy) as err:
        with gate.slot():
            pass
    assert err.value.retry_after_s >= 1 and "busy" in str(err.value)
    release.set()
    a.join()
    b.join()
    assert gate.running == 0 and gate.waiting == 0


@pytest.mark.parametrize("workers,depth", [(0, 1), (1, -1)])
def test_bad_sizes_are_refused(workers, depth):
    with pytest.raises(ValueError):
        FitGate(workers, depth)


# --- feature --------------------------------------------------------------------------------


def test_callers_are_served_in_arrival_order():
    gate = FitGate(1, 16)
    order = []
    t0, release = hold_the_slot(gate)

    def later(i):
        with gate.slot():
            order.append(i)
            time.sleep(0.005)

    threads = []
    for i in range(8):
        threads.append(start(later, i))
        wait_until(lambda i=i: gate.waiting >= i + 1)  # queued in this order
    release.set()
    for th in [t0, *threads]:
        th.join()
    assert order == list(range(8))


def test_a_reserved_place_is_kept_while_the_request_prepares():
    gate = FitGate(1, 4)
    order, reserved = [], threading.Event()
    t0, release = hold_the_slot(gate)

    def slow_to_prepare():  # arrives first, decodes long
        with gate.reserve():
            reserved.set()
            time.sleep(0.3)
            with gate.slot():
                order.append("early")

    def quick():  # arrives later, ready at once
        with gate.slot():
            order.append("late")

    a = start(slow_to_prepare)
    reserved.wait(5)
    b = start(quick)
    wait_until(lambda: gate.waiting >= 2)
    release.set()
    for th in (t0, a, b):
        th.join()
    assert order == ["early", "late"]


def test_an_unused_reservation_gives_its_place_back():
    gate = FitGate(1, 1)
    with pytest.raises(ValueError):
        with gate.reserve():
            raise ValueError("a bad upload")
    assert gate.waiting == 0 and gate.running == 0
    with gate.slot():
        pass


def test_the_service_answers_503_with_retry_after_when_full(settings_factory, shot, monkeypatch):
    import app.api.routes.fit as fit_route
    from app.main import create_app

    inside, release = threading.Event(), threading.Event()
    real = fit_route.fit_prepared

    def slow(*a, **k):
        inside.set()
        release.wait(10)
        return real(*a, **k)

    monkeypatch.setattr(fit_route, "fit_prepared", slow)
    with TestClient(create_app(settings_factory(fit_workers=1, fit_queue_depth=0))) as c:
        first = {}
        th = threading.Thread(
            target=lambda: first.update(r=c.post("/v1/fit", files=[shot.part()], data=known_pose_fields(shot)))
        )
        th.start()
        assert inside.wait(10)
        r = c.post("/v1/fit", files=[shot.part()], data=known_pose_fields(shot))
        assert r.status_code == 503 and int(r.headers["retry-after"]) >= 1
        assert "busy" in r.json()["detail"]
        release.set()
        th.join()
        assert first["r"].status_code == 200 and int(first["r"].headers["x-queue-wait-ms"]) >= 0
