"""One BLAS thread for work made of many small matrix products.

A fit runs thousands of products of a few thousand rows by 3-10 columns (light searches, pose
perturbations). OpenBLAS hands such a product to its threads, and the hand-over costs more than
the product, much more on a busy machine: one light-direction search over 1,600 body samples
took 63 ms median with the default threads and 7.8 ms with one, inside a fit on two busy cores
(the renderer's llvmpipe threads and other jobs compete for the same cores).

``single_thread_blas()`` is a context manager (threadpoolctl). BLAS thread limits are
process-wide, and OpenBLAS takes a raised limit only from the thread that lowered it (seen with
OpenBLAS 0.3.31), so each user restores its own. Two threads inside at once can leave the
process at one BLAS thread: large products lose some speed, nothing else changes.
"""

from __future__ import annotations

import contextlib
from functools import lru_cache


@lru_cache(maxsize=1)
def _controller():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def single_thread_blas():
    """A context manager running its body with BLAS limited to one thread."""
    try:
        return _controller().limit(limits=1, user_api="blas")
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        return contextlib.nullcontext()
