"""app.services.progress on its own: the estimate's worked number, the running medians, the plan
skipping ahead, expiry and the bound, an id in use, and a tracker handed to a job."""

from __future__ import annotations

import threading

import pytest

from app.services import progress
from app.services.progress import DEFAULT_MS, Medians, ProgressStore


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock(monkeypatch):
    c = Clock()
    monkeypatch.setattr(progress.time, "monotonic", c)
    return c


# ----------------------------------------------------------------------------- smoke


def test_without_a_tracker_every_hook_does_nothing():
    assert progress.current() is None
    progress.begin("match")
    with progress.stage("fit"):
        pass
    progress.stage("compare")
    progress.hand_over(object(), "job")
    assert progress.job_tracker(object(), "job") is None


# ----------------------------------------------------------------------------- feature


def test_the_worked_number_of_the_docstring(clock):
    store = ProgressStore()
    for key, ms in {"decode": 200, "fit": 12_000, "views": 3_000, "compare": 1_500, "previews": 1_500}.items():
        store.medians.add("match", key, ms)
    t = store.open("worked-number")
    t.begin("match")
    with progress.attached(t):
        progress.stage("decode")
        progress.stage("decode")
        progress.stage("fit")
        clock.t += 4.0
        p = t.snapshot()
    assert (p["stage"], p["stages_done"], p["stages_total"]) == ("fit", 2, 8)
    assert p["label"] == "fitting the reference: pose search, paint and light"
    assert p["eta_ms"] == 8_000 + 3_000 + 12_000 + 3_000 + 1_500 + 1_500 and p["measured"]
    assert p["stage_elapsed_ms"] == 4_000


def test_medians_per_kind_then_per_stage_then_the_default():
    m = Medians()
    assert m.estimate("match", "fit") == (DEFAULT_MS["fit"], False)
    m.add("fit", "fit", 5_000)
    assert m.estimate("match", "fit") == (5_000, True)  # measured on another kind's fit
    for ms in (9_000, 1_000, 7_000):
        m.add("match", "fit", ms)
    assert m.estimate("match", "fit") == (7_000, True)
    for ms in range(100):
        m.add("match", "rank", float(ms))
    assert m.estimate("match", "rank")[0] == 84.0  # the last 31 (69..99): the median 84


def test_a_stage_not_ahead_is_ignored_and_skipped_ones_count_done(clock):
    store = ProgressStore()
    t = store.open("skip-ahead")
    t.begin("recognize")
    with progress.attached(t):
        progress.stage("fit")
        progress.stage("rank")  # the two-stage search: no load, no views
        assert t.snapshot()["stages_done"] == 4
        progress.stage("fit")  # behind: ignored
        assert t.snapshot()["stage"] == "rank"
    assert t.snapshot()["state"] == "done"
    assert store.medians.estimate("recognize", "load")[1] is False  # skipped: nothing measured


def test_a_gap_before_a_fit_reads_queued_and_is_not_timed(clock):
    store = ProgressStore()
    t = store.open("queued-one")
    t.begin("fit")
    with progress.attached(t):
        with progress.stage("decode"):
            clock.t += 0.5
        clock.t += 30.0  # waiting for a fit slot
        assert t.snapshot()["stage"] == "queued"
        with progress.stage("fit"):
            clock.t += 2.0
    assert store.medians.estimate("fit", "decode") == (500.0, True)
    assert store.medians.estimate("fit", "fit") == (2_000.0, True)


def test_a_raised_block_ends_failed_and_times_nothing(clock):
    store = ProgressStore()
    t = store.open("raises-one")
    t.begin("fit")
    with pytest.raises(RuntimeError), progress.attached(t):
        progress.stage("decode")
        clock.t += 1.0
        raise RuntimeError("boom")
    assert t.snapshot()["state"] == "failed"
    assert store.medians.estimate("fit", "decode")[1] is False


def test_a_tracker_handed_to_a_job_goes_on_in_the_job_thread(clock):
    services = type("S", (), {"progress": ProgressStore()})()
    t = services.progress.open("job-handed")
    with progress.attached(t):
        progress.begin("enrol", 2)
        progress.hand_over(services, "job-1")
    assert t.snapshot()["state"] == "running"  # the request ended, the job has not

    def job():
        with progress.attached(progress.job_tracker(services, "job-1"), job=True):
            for _ in range(2):
                for key in ("decode", "fit", "views", "store"):
                    progress.stage(key)

    th = threading.Thread(target=job)
    th.start()
    th.join()
    p = t.snapshot()
    assert p["state"] == "done" and p["stages_done"] == p["stages_total"] == 8


# ----------------------------------------------------------------------------- exception and cardinality


@pytest.mark.parametrize("bad", ["", "short", "x" * 65, "a b c d e f", "ünïcödé-id"])
def test_a_bad_id_is_refused(bad):
    with pytest.raises(ValueError):
        ProgressStore().open(bad)


def test_an_id_in_use_is_refused_until_its_request_ends():
    store = ProgressStore()
    t = store.open("in-use-0001")
    assert store.open("in-use-0001") is None
    t.finish()
    assert store.open("in-use-0001") is not None


def test_the_store_is_bounded_and_finished_entries_expire(clock):
    store = ProgressStore(max_entries=4, keep_s=10.0)
    for i in range(10):
        clock.t += 1.0
        store.open(f"bounded-{i:03d}")
    assert len(store) == 4 and store.get("bounded-009") is not None and store.get("bounded-000") is None
    for i in range(6, 10):
        store.get(f"bounded-{i:03d}").finish()
    clock.t += 11.0
    assert len(store) == 0
