"""Fitting a folder's images on every core, and telling the user how far it got.

``fit_images`` fits the images ``fit_gallery`` found no cached fit for, and ``compare_in_pool``
computes the NMD matrices row by row in the same workers (``worker_pool``: they start once;
each loads the fits once, from one pickle file the parent writes). Fitting runs in this process with
one worker (or a caller's ``fit_fn``), else in a *spawn* process pool (never fork: a forked
child would inherit the parent's GL context and renderer thread, engine.render.renderer; each
spawned worker opens its own, one GL context per process). Results come back in input order
whatever order the workers finish in, and a worker returns the whole Fit (its arrays exactly,
not ``Fit.dumps``'s 16-bit crop), so 1 and N workers give the same fits and the same report
digits. Workers get the parent's engine folders (user templates, pose library cache), since
the engine reads no environment.

``progress``: ``"bar"`` (a tqdm bar on stderr, for a terminal), ``"log"`` (a line on stderr every
``LOG_EVERY_S`` seconds and at the end: done / total, elapsed, estimated time left), or
None / False (quiet). ``True`` means ``"bar"`` (the old boolean).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import pickle
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

import numpy as np

from engine.core.errors import VmatchError
from engine.matching.recipe import FitRecipe

from .rates import DistancesTo

LOG_EVERY_S = 10.0


class ProgressLog:
    """Periodic ``desc: done/total (pct), elapsed, ETA`` lines on stderr (``"log"`` mode)."""

    def __init__(self, desc: str, total: int, every_s: float = LOG_EVERY_S, stream=None) -> None:
        self.desc, self.total, self.every_s = desc, total, every_s
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = self.last = time.perf_counter()
        self.done = 0

    def update(self, n: int = 1) -> None:
        """Count ``n`` more done; write a line when ``every_s`` passed or all are done."""
        self.done += n
        now = time.perf_counter()
        if now - self.last >= self.every_s or self.done >= self.total:
            self.last = now
            self.stream.write(self.line(now - self.t0) + "\n")
            self.stream.flush()

    def line(self, elapsed: float) -> str:
        """The progress line after ``elapsed`` seconds.

        >>> p = ProgressLog("fitting", 50); p.done = 10; p.line(30.0)
        'fitting: 10/50 (20 %), 30 s elapsed, about 2 min 0 s left'
        """
        pct = 100 * self.done / max(1, self.total)
        left = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        eta = "unknown" if left != left else _duration(left)
        return f"{self.desc}: {self.done}/{self.total} ({pct:.0f} %), {_duration(elapsed)} elapsed, about {eta} left"


def _duration(s: float) -> str:
    s = int(round(s))
    return f"{s // 60} min {s % 60} s" if s >= 60 else f"{s} s"


def progress_iter(it: Iterable, mode, desc: str, total: int) -> Iterable:
    """``it`` reporting its progress as ``mode`` says (module docstring)."""
    if not mode:
        return it
    if mode == "log":
        return _logged(it, ProgressLog(desc, total))
    from tqdm import tqdm

    return tqdm(it, desc=desc, total=total, file=sys.stderr, leave=False)


def _logged(it: Iterable, log: ProgressLog):
    for x in it:
        yield x
        log.update()


def portable(fit):
    """``fit`` without what is per process (its looked-up template, its render cache), views
    likewise, so it pickles small and exactly; the template is looked up again on use."""
    views = {t: replace(v, _template=None, _cache={}) for t, v in fit.template_views.items()}
    return replace(fit, _template=None, _cache={}, template_views=views)


def _init_worker(templates_dir: str | None, cache_root: str | None) -> None:
    from engine.pose.library import set_cache_dir
    from engine.templates.registry import set_templates_dir

    set_templates_dir(templates_dir)
    set_cache_dir(cache_root)


def _fit_one(path: Path, spectrum: str, kwargs: dict, recipe: FitRecipe, fit_fn=None):
    """(fit, None) or (None, the message of the VmatchError that stopped it)."""
    from .gallery_folder import read_gallery_image

    image, _ = read_gallery_image(path, spectrum)
    try:
        return recipe.fit(image, spectrum, fit_fn=fit_fn, **kwargs), None
    except VmatchError as exc:  # this image fails, the experiment goes on
        return None, str(exc)


def _fit_portable(path: Path, spectrum: str, kwargs: dict, recipe: FitRecipe):
    fit, err = _fit_one(path, spectrum, kwargs, recipe)
    return (None if fit is None else portable(fit)), err


@contextlib.contextmanager
def worker_pool(workers: int):
    """A spawn ProcessPoolExecutor of ``workers`` processes with this process's engine folders
    (None for fewer than two: work stays in this process). Shared by the fitting and the
    comparing of one experiment, so the workers start (imports, GL context) once."""
    if workers <= 1:
        yield None
        return
    from engine.pose.library import cache_dir
    from engine.templates.registry import templates_dir

    with ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker,
        initargs=(templates_dir(), str(cache_dir())),
    ) as pool:
        yield pool


def _completed(futures: dict, progress, desc: str):
    """(key, result) of each future as it finishes, counted on a bar or in log lines."""
    log = ProgressLog(desc, len(futures)) if progress == "log" else None
    bar = None
    if progress and progress != "log":
        from tqdm import tqdm

        bar = tqdm(total=len(futures), desc=desc, file=sys.stderr, leave=False)
    for fut in as_completed(futures):
        yield futures[fut], fut.result()
        if log is not None:
            log.update()
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.close()


def fit_images(
    tasks: Sequence[tuple[int, Path, dict]],
    spectrum: str,
    recipe: FitRecipe,
    workers: int = 1,
    progress=None,
    fit_fn: Callable | None = None,
    on_result: Callable | None = None,
    pool=None,
) -> dict:
    """Fit each ``(index, path, fit kwargs)`` of ``tasks``; returns {index: (fit or None, error
    or None)}. ``on_result(index, fit, error)`` is called as each finishes (the cache stores it
    at once). ``pool`` (``worker_pool``), or ``workers`` > 1 for one of its own, fits in worker
    processes; a caller's ``fit_fn`` (which need not pickle) always fits here."""
    out: dict = {}
    if fit_fn is not None or len(tasks) <= 1 or (pool is None and workers <= 1):
        for i, path, kw in progress_iter(tasks, progress, "fitting", len(tasks)):
            out[i] = _fit_one(path, spectrum, kw, recipe, fit_fn)
            if on_result is not None:
                on_result(i, *out[i])
        return out
    with contextlib.ExitStack() as stack:
        if pool is None:
            pool = stack.enter_context(worker_pool(min(workers, len(tasks))))
        futures = {pool.submit(_fit_portable, path, spectrum, kw, recipe): i for i, path, kw in tasks}
        for i, res in _completed(futures, progress, "fitting"):
            out[i] = res
            if on_result is not None:
                on_result(i, *res)
    return dict(sorted(out.items()))


def engine_distances(fits: Sequence, method: str) -> DistancesTo:
    """The engine's NMD between fits as a ``DistancesTo`` (None fits give NaN)."""
    from engine.matching import match as engine_match

    batched = getattr(engine_match, "nmd_against_many", None)

    def distances_to(i: int, js: np.ndarray) -> np.ndarray:
        out = np.full(len(js), np.nan)
        target = fits[i]
        if target is None:
            return out
        ok = [t for t, j in enumerate(js) if fits[j] is not None]
        refs = [fits[js[t]] for t in ok]
        if not refs:
            return out
        if batched is not None:
            vals = batched(target, refs, method)
        else:
            vals = [engine_match.match_fits(r, target, method).nmd for r in refs]
        out[ok] = np.asarray([float(v) for v in vals])
        return out

    return distances_to


_shared_fits: dict = {}  # per worker process: the fits file it loaded (path -> fits)


def _compare_rows(fits_path: str, methods: Sequence[str], rows: Sequence[int]):
    """In a worker: rows ``rows`` of every method's matrix (``distance_matrices`` of the rows)."""
    from engine.matching.match import drop_rendered_views

    if fits_path not in _shared_fits:
        _shared_fits.clear()
        with open(fits_path, "rb") as f:
            _shared_fits[fits_path] = pickle.load(f)
    fits = _shared_fits[fits_path]
    n = len(fits)
    fns = {m: engine_distances(fits, m) for m in methods}
    out = {m: {} for m in methods}
    seconds = dict.fromkeys(methods, 0.0)
    for i in rows:
        js = np.array([j for j in range(n) if j != i], dtype=np.int64)
        for m, fn in fns.items():
            t0 = time.perf_counter()
            out[m][i] = np.asarray(fn(i, js), dtype=np.float64).reshape(len(js)) if len(js) else js * 0.0
            seconds[m] += time.perf_counter() - t0
        drop_rendered_views(fits[i])
    return out, seconds


def compare_in_pool(pool, fits: Sequence, methods: Sequence[str], progress=None, chunk: int = 2):
    """Every method's ``D[i, j]`` (i != j; NaN diagonal) computed by the pool's workers, rows in
    chunks of ``chunk``; the same numbers ``distance_matrices`` gives. Returns (matrices, the
    workers' seconds per method)."""
    n = len(fits)
    mats = {m: np.full((n, n), np.nan) for m in methods}
    seconds = dict.fromkeys(methods, 0.0)
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "fits.pickle")
        with open(path, "wb") as f:
            pickle.dump([None if fit is None else portable(fit) for fit in fits], f, protocol=pickle.HIGHEST_PROTOCOL)
        chunks = [list(range(a, min(a + chunk, n))) for a in range(0, n, chunk)]
        futures = {pool.submit(_compare_rows, path, list(methods), rows): k for k, rows in enumerate(chunks)}
        for _, (rows_out, secs) in _completed(futures, progress, "comparing"):
            for m in methods:
                for i, vals in rows_out[m].items():
                    mats[m][i, [j for j in range(n) if j != i]] = vals
                seconds[m] += secs[m]
    return mats, seconds
