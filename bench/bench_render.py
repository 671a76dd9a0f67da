"""Render speed: per-frame G-buffer time for each template's search and render mesh.

Prints a table of medians (ms) over ``--frames`` views (an azimuth sweep at 15 degrees
elevation) at 320x240 and 640x480, plus the render/search ratio measured side by side, and
the time to build all five built-in templates. A second table times the geometric edge map
(``RenderOutput.edges``) on the same G-buffers against the old whole-frame numpy version kept in
tests/engine/render/test_renderer.py, side by side, for that sweep and for close-ups where the vehicle
fills the frame, and counts the pixels where the two disagree (should be 0).
Run: ``.venv/bin/python -m bench.bench_render``.
"""

from __future__ import annotations

import os
import statistics
import sys
import time

from bench.common import parser, run
from engine.core.camera import Intrinsics, look_at
from engine.render.renderer import geometric_edges, get_renderer
from engine.templates.registry import CATEGORIES, build_builtin, get_template
from tests.engine.render.test_renderer import _geometric_edges_reference

SIZES = ((320, 240), (640, 480))


def time_frames(renderer, mesh, K, poses, with_edges: bool) -> float:
    renderer.render(mesh, poses[0], K)  # upload + warm-up
    ts = []
    for p in poses:
        t0 = time.perf_counter()
        g = renderer.render(mesh, p, K)
        if with_edges:
            g.edges  # noqa: B018 - the edge map is what pose search consumes
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts) * 1e3


def sweep(template, frames: int, distance: float) -> list:
    """Azimuth sweep at 15 degrees elevation, ``distance`` x the template's larger extent."""
    L, _, H = template.dimensions_m
    return [look_at(360.0 * i / frames, 15, distance * max(L, H), target=(0, 0, H / 2)) for i in range(frames)]


def time_edges(renderer, mesh, K, poses) -> tuple[float, float, float, int]:
    """Median wall ms of the fast and the reference edge map on the same G-buffers (interleaved
    per frame so that both see the same machine load), the fast one's median CPU ms on this
    thread (what a busy shared machine cannot inflate), and the total count of differing pixels."""
    fast, fast_cpu, ref, differ = [], [], [], 0
    for p in poses:
        g = renderer.render(mesh, p, K)
        args = (g.normals, g.depth, g.part, g.tri >= 0)
        t0, c0 = time.perf_counter(), time.thread_time()
        e_fast = geometric_edges(*args)
        t1, c1 = time.perf_counter(), time.thread_time()
        e_ref = _geometric_edges_reference(*args)
        t2 = time.perf_counter()
        fast.append(t1 - t0)
        fast_cpu.append(c1 - c0)
        ref.append(t2 - t1)
        differ += int((e_fast != e_ref).sum())
    ms = [statistics.median(v) * 1e3 for v in (fast, ref, fast_cpu)]
    return ms[0], ms[1], ms[2], differ


def edge_table(renderer, frames: int) -> None:
    print(
        f"\nedge map (RenderOutput.edges), render mesh, median ms over {frames} frames: fast vs old "
        f"whole-frame numpy reference (wall), fast's CPU ms, differing pixels; "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    )
    head = f"{'model':8s} {'view':6s}"
    for w, h in SIZES:
        head += f" | {w}x{h}: {'fast':>6s} {'ref':>7s} {'ref/fast':>8s} {'cpu':>5s} {'differ':>6s}"
    print(head)
    print("-" * len(head))
    for distance, view in ((2.2, "sweep"), (1.0, "close")):
        for c in CATEGORIES:
            t = get_template(c)
            poses = sweep(t, frames, distance)
            row = f"{c:8s} {view:6s}"
            for w, h in SIZES:
                f, r, cpu, differ = time_edges(renderer, t.render, Intrinsics.default(w, h), poses)
                row += f" | {'':8s} {f:6.2f} {r:7.2f} {r / f:8.1f} {cpu:5.2f} {differ:6d}"
            print(row)


def main(argv=None) -> int:
    ap = parser(__doc__)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--edges", action="store_true", help="include the edge map in each frame's time")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    for c in CATEGORIES:
        build_builtin(c)
    build_s = time.perf_counter() - t0

    r = get_renderer()
    print(f"GL_RENDERER: {r.gl_renderer}")
    print(f"building the five built-in templates (uncached): {build_s * 1e3:.0f} ms")
    print(f"median ms per frame over {args.frames} frames{' (G-buffers + edges)' if args.edges else ' (G-buffers)'}")
    head = f"{'model':8s} {'tris r/s':>12s}"
    for w, h in SIZES:
        head += f" | {w}x{h}: {'search':>7s} {'render':>7s} {'ratio':>5s}"
    print(head)
    print("-" * len(head))
    for c in CATEGORIES:
        t = get_template(c)
        poses = sweep(t, args.frames, 2.2)
        row = f"{c:8s} {t.render.n_triangles:>6d}/{t.search.n_triangles:<5d}"
        for w, h in SIZES:
            K = Intrinsics.default(w, h)
            s = time_frames(r, t.search, K, poses, args.edges)
            d = time_frames(r, t.render, K, poses, args.edges)
            row += f" | {'':8s} {s:7.2f} {d:7.2f} {d / s:5.2f}"
        print(row)
    edge_table(r, args.frames)
    return 0


if __name__ == "__main__":
    sys.exit(run(main))
