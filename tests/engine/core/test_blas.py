"""engine.core.blas: one BLAS thread inside, the previous limit restored after."""

import threading

import numpy  # noqa: F401  (threadpoolctl sees BLAS once numpy has loaded it)
import pytest
from threadpoolctl import threadpool_info

from engine.core.blas import single_thread_blas


def _blas_threads() -> list[int]:
    return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]


@pytest.fixture
def blas_before():
    before = _blas_threads()
    if not before:
        pytest.skip("numpy has no BLAS threadpool threadpoolctl can see")
    return before


class TestSmoke:
    def test_one_thread_inside_restored_after(self, blas_before):
        with single_thread_blas():
            assert _blas_threads() == [1] * len(blas_before)
        assert _blas_threads() == blas_before


class TestFeature:
    def test_a_thread_restores_its_own_limit(self, blas_before):
        """Enrolment jobs fit on worker threads: the limit must come back there too."""
        seen = []

        def job():
            with single_thread_blas():
                seen.append(_blas_threads())
            seen.append(_blas_threads())

        t = threading.Thread(target=job)
        t.start()
        t.join(5)
        assert seen == [[1] * len(blas_before), blas_before]

    def test_restored_when_the_body_raises(self, blas_before):
        with pytest.raises(ValueError):
            with single_thread_blas():
                raise ValueError("boom")
        assert _blas_threads() == blas_before
