"""Headless EGL renderer: G-buffers of a part-labelled mesh under a pose, on one GL thread.

A moderngl standalone context (``backend="egl"``; Mesa llvmpipe on machines without a GPU)
lives on one dedicated thread; every caller in the process goes through it, because a GL
context is current on one thread only. Never fork after the first render (use spawn).

Per view the renderer returns, as numpy arrays of the image size (row 0 = top):
  normals   (H, W, 3) float32 unit normals in the camera frame (OpenCV axes), 0 outside
  depth     (H, W)    float32 camera z in metres, +inf outside the vehicle
  part      (H, W)    int8    PART_* id, -1 outside
  tri       (H, W)    int32   face index into the mesh, -1 outside
  mask      (H, W)    bool    vehicle pixels (visibility)
  edges     (H, W)    bool    geometric edges: silhouette, creases (normal jump > 30 deg),
                                part boundaries and depth discontinuities of visible geometry

Arrays may be read-only views (copy before writing). Conventions are the contract's (see engine.core.camera):
a pixel (u, v) of the output holds the
surface point that projects to u = fx X/Z + cx, v = fy Y/Z + cy.
"""

from __future__ import annotations

import atexit
import queue
import threading
from concurrent.futures import Future
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from engine.core.camera import Intrinsics, Pose, gl_projection
from engine.core.errors import InputError, RendererUnavailable
from engine.core.mesh import LabeledMesh

_VERTEX_SHADER = """
#version 330
uniform mat4 mvp;      // clip = P * [R t] * X  (OpenCV camera, w = Z)
uniform mat3 rot;      // R: vehicle -> camera rotation for normals
uniform mat4 modelview;
in vec3 in_pos;
in vec3 in_nrm;
in float in_part;
out vec3 v_nrm;
out float v_depth;
flat out int v_part;
void main() {
    vec4 pc = modelview * vec4(in_pos, 1.0);
    v_depth = pc.z;
    v_nrm = rot * in_nrm;
    v_part = int(in_part + 0.5);
    gl_Position = mvp * vec4(in_pos, 1.0);
}
"""

_FRAGMENT_SHADER = """
#version 330
in vec3 v_nrm;
in float v_depth;
flat in int v_part;
layout(location = 0) out vec4 out_geom;   // normal xyz, depth
layout(location = 1) out ivec2 out_ids;   // triangle id + 1, part id + 1 (0 = background)
void main() {
    vec3 n = normalize(v_nrm);
    out_geom = vec4(n, v_depth);
    out_ids = ivec2(gl_PrimitiveID + 1, v_part + 1);
}
"""


@dataclass
class RenderOutput:
    """G-buffers of one view (see module docstring for shapes and conventions)."""

    normals: np.ndarray
    depth: np.ndarray
    part: np.ndarray
    tri: np.ndarray
    pose: Pose
    intrinsics: Intrinsics

    @property
    def mask(self) -> np.ndarray:
        """Pixels the mesh covers."""
        return self.tri >= 0

    @cached_property
    def edges(self) -> np.ndarray:
        """Silhouette, crease and part-boundary pixels (``geometric_edges``)."""
        return geometric_edges(self.normals, self.depth, self.part, self.tri >= 0)

    @property
    def bbox(self) -> tuple[int, int, int, int] | None:
        """Tight [x, y, w, h] of the vehicle pixels, or None when nothing is visible."""
        return _mask_bbox(self.mask)


def geometric_edges(
    normals: np.ndarray,
    depth: np.ndarray,
    part: np.ndarray,
    mask: np.ndarray,
    crease_deg: float = 30.0,
    depth_jump: float = 0.05,
) -> np.ndarray:
    """Edge map (H, W) bool of visible geometry from G-buffers.

    A pixel is an edge when it is on the vehicle and one 4-neighbour is background
    (silhouette), of another part, has a normal more than ``crease_deg`` away, or lies
    more than ``depth_jump`` (relative: |za - zb| / min(za, zb), e.g. 0.05 at 4 m is 0.2 m)
    nearer/farther (occlusion boundary). The image border is not a silhouette.

    Only the vehicle's bounding box grown by one pixel can hold edges, so the work runs on that
    crop, in float32 with OpenCV arithmetic, in bands of rows: ~1-3 ms CPU at 640x480 against
    30-90 ms for the whole-frame numpy formulation (bench/bench_render.py). Depths are positive
    camera z (as rendered); the result is bit-identical to that formulation, kept in
    tests/engine/render/test_renderer.py.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2 or depth.shape != mask.shape or part.shape != mask.shape or normals.shape != mask.shape + (3,):
        raise InputError(
            f"G-buffer shapes disagree: normals {normals.shape}, depth {depth.shape}, "
            f"part {part.shape}, mask {mask.shape}"
        )
    H, W = mask.shape
    edges = np.zeros((H, W), dtype=bool)
    box = _mask_bbox(mask)
    if box is None:
        return edges
    x, y, w, h = box
    # One pixel of background around the box keeps the silhouette test inside the crop.
    crop = (slice(max(y - 1, 0), min(y + h + 1, H)), slice(max(x - 1, 0), min(x + w + 1, W)))
    m = np.ascontiguousarray(mask[crop])
    p, z, n = part[crop], depth[crop], normals[crop]
    cos_lim = _float32_not_below(np.cos(np.radians(crease_deg)))
    jump = np.float32(depth_jump)
    e = np.zeros(m.shape, dtype=bool)
    # Bands of rows keep the float temporaries in cache (~25% faster than the whole crop);
    # each band takes one row of the next so that the vertical pairs across the cut are seen.
    for r0 in range(0, m.shape[0], _BAND_ROWS):
        rows = slice(r0, min(r0 + _BAND_ROWS + 1, m.shape[0]))
        _mark_pair_edges(m[rows], p[rows], z[rows], n[rows], e[rows], cos_lim, jump)
    e &= m
    edges[crop] = e
    return edges


def _mark_pair_edges(m, p, z, n, e, cos_lim, jump) -> None:
    """OR into ``e`` both pixels of every 4-neighbour pair of the band that differs in mask or
    part, meets at a crease (dot < cos_lim) or at a relative depth jump (> jump)."""
    z = np.ascontiguousarray(z, dtype=np.float32)
    nx, ny, nz = (np.ascontiguousarray(n[..., i], dtype=np.float32) for i in range(3))
    for a, b in _NEIGHBOUR_PAIRS:
        if m[a].size == 0:  # a one-pixel-wide crop has no pairs along this axis
            continue
        # Mask pairs that differ are silhouettes; pairs that are both background are never
        # kept (the caller's ``& mask``), so the inner tests need no "both on the vehicle" term.
        hit = m[a] != m[b]
        hit |= p[a] != p[b]
        # Same float32 products, summed in the same order, as (na * nb).sum(-1).
        dot = cv2.multiply(nx[a], nx[b])
        cv2.add(dot, cv2.multiply(ny[a], ny[b]), dst=dot)
        cv2.add(dot, cv2.multiply(nz[a], nz[b]), dst=dot)
        hit |= dot < cos_lim
        # NaN from inf - inf (background pairs) compares False, as it should.
        rel = cv2.divide(cv2.absdiff(z[a], z[b]), cv2.min(z[a], z[b]))
        hit |= rel > jump
        e[a] |= hit
        e[b] |= hit


_BAND_ROWS = 64
# (first, second) slices of the horizontal and the vertical 4-neighbour pairs.
_NEIGHBOUR_PAIRS = (
    ((slice(None), slice(0, -1)), (slice(None), slice(1, None))),
    ((slice(0, -1), slice(None)), (slice(1, None), slice(None))),
)


def _float32_not_below(c: float) -> np.float32:
    """The smallest float32 >= c: a float32 x is < it exactly when x < c (in float64),
    e.g. cos 30 deg = 0.8660254037844387 -> 0.86602545 (float32(c) = 0.8660254 is below c)."""
    c32 = np.float32(c)
    return np.nextafter(c32, np.float32(np.inf)) if c32 < c else c32


def _mask_bbox(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """Tight [x, y, w, h] of the True pixels of a 2-D bool mask, or None when there are none."""
    x, y, w, h = cv2.boundingRect(np.ascontiguousarray(mask).view(np.uint8))
    return None if w == 0 else (int(x), int(y), int(w), int(h))


class _GLThread:
    """Owns the GL context; runs submitted callables one at a time on its own thread."""

    def __init__(self) -> None:
        self._q: queue.Queue = queue.Queue()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.info: dict = {}
        self._thread = threading.Thread(target=self._run, name="vmatch-gl", daemon=True)
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            raise self._error

    def _run(self) -> None:
        try:
            self._init_gl()
        except BaseException as exc:  # reported to the constructor's caller
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        while True:
            item = self._q.get()
            if item is None:
                break
            fn, fut = item
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                fut.set_result(fn(self))
            except BaseException as exc:
                fut.set_exception(exc)
        self.ctx.release()

    def _init_gl(self) -> None:
        try:
            import moderngl
        except ImportError as exc:
            raise RendererUnavailable(f"moderngl is not installed ({exc}); run 'pip install moderngl'") from None
        try:
            self.ctx = moderngl.create_standalone_context(backend="egl", require=330)
        except Exception as exc:
            raise RendererUnavailable(
                "cannot start headless OpenGL through EGL; install Mesa's EGL with "
                "'apt-get install libegl1 libgl1-mesa-dri' "
                f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'no detail'})"
            ) from None
        self.info = {k: str(v) for k, v in self.ctx.info.items() if k.startswith("GL_")}
        self.prog = self.ctx.program(vertex_shader=_VERTEX_SHADER, fragment_shader=_FRAGMENT_SHADER)
        self.meshes: dict[str, tuple] = {}
        self.targets: dict[tuple[int, int], tuple] = {}

    def submit(self, fn) -> Future:
        fut: Future = Future()
        self._q.put((fn, fut))
        return fut

    def close(self) -> None:
        self._q.put(None)
        self._thread.join(timeout=5)


class Renderer:
    """Thread-safe front of the GL thread. Use ``get_renderer()`` for the process singleton."""

    MAX_CACHED_MESHES = 64

    def __init__(self) -> None:
        self._gl = _GLThread()

    @property
    def gl_renderer(self) -> str:
        """The GL_RENDERER string, e.g. 'llvmpipe (LLVM 15.0.6, 256 bits)'."""
        return self._gl.info.get("GL_RENDERER", "unknown")

    def render(
        self, mesh: LabeledMesh, pose: Pose, K: Intrinsics, near: float = 0.1, far: float = 500.0
    ) -> RenderOutput:
        """Render the G-buffers of ``mesh`` seen from ``pose`` through ``K``."""
        if K.width < 1 or K.height < 1 or K.width > 8192 or K.height > 8192:
            raise ValueError(f"render size {K.width}x{K.height} is out of range")
        fut = self._gl.submit(lambda gl: _render_on_gl_thread(gl, mesh, pose, K, near, far))
        geom, ids = fut.result()
        tri = ids[..., 0] - 1
        depth = geom[..., 3].copy()
        depth[tri < 0] = np.inf
        return RenderOutput(
            normals=geom[..., :3],  # cleared to 0 outside the vehicle
            depth=depth,
            part=(ids[..., 1] - 1).astype(np.int8),
            tri=tri,
            pose=pose,
            intrinsics=K,
        )

    def close(self) -> None:
        """Release the GL context and its thread."""
        self._gl.close()


def _mesh_buffers(gl: _GLThread, mesh: LabeledMesh):
    """Upload (once) the unindexed vertex stream: every face has its own three corners so that
    gl_PrimitiveID is the face index and per-corner normals keep creases sharp."""
    hit = gl.meshes.get(mesh.key)
    if hit is not None and hit[0] is mesh:
        return hit[1]
    if hit is not None:  # same key, other geometry: free both GL objects
        gl.meshes.pop(mesh.key)
        hit[1].release()
        hit[2].release()
    if len(gl.meshes) >= Renderer.MAX_CACHED_MESHES:
        old_key = next(iter(gl.meshes))
        old = gl.meshes.pop(old_key)
        old[1].release()
        old[2].release()
    F = len(mesh.faces)
    pos = mesh.vertices[mesh.faces].reshape(-1, 3)
    nrm = mesh.corner_normals.reshape(-1, 3)
    part = np.repeat(mesh.face_parts.astype(np.float64), 3)[:, None]
    # float32 only: float64 vertex data draws nothing, silently.
    data = np.hstack([pos, nrm, part]).astype(np.float32)
    vbo = gl.ctx.buffer(data.tobytes())
    vao = gl.ctx.vertex_array(gl.prog, [(vbo, "3f 3f 1f", "in_pos", "in_nrm", "in_part")])
    gl.meshes[mesh.key] = (mesh, vao, vbo, F)
    return vao


def _target(gl: _GLThread, w: int, h: int):
    t = gl.targets.get((w, h))
    if t is None:
        if len(gl.targets) > 8:
            for fbo, *bufs in gl.targets.values():
                fbo.release()
                for b in bufs:
                    b.release()
            gl.targets.clear()
        geom = gl.ctx.renderbuffer((w, h), components=4, dtype="f4")
        ids = gl.ctx.renderbuffer((w, h), components=2, dtype="i4")
        depth = gl.ctx.depth_renderbuffer((w, h))
        fbo = gl.ctx.framebuffer(color_attachments=[geom, ids], depth_attachment=depth)
        t = (fbo, geom, ids, depth)
        gl.targets[(w, h)] = t
    return t[0]


def _render_on_gl_thread(gl: _GLThread, mesh: LabeledMesh, pose: Pose, K: Intrinsics, near: float, far: float):
    import moderngl

    vao = _mesh_buffers(gl, mesh)
    W, H = K.width, K.height
    fbo = _target(gl, W, H)
    fbo.use()
    gl.ctx.viewport = (0, 0, W, H)
    # Integer attachments can only be cleared to 0: ids are stored +1 so 0 is background.
    fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
    gl.ctx.enable(moderngl.DEPTH_TEST)
    gl.ctx.disable(moderngl.CULL_FACE)
    M = np.eye(4)
    M[:3, :3] = pose.R
    M[:3, 3] = pose.t
    P = gl_projection(K, near, far)
    # moderngl takes column-major matrices: pass the transpose of our row-major ones.
    gl.prog["mvp"].write((P @ M).T.astype("f4").tobytes())
    gl.prog["modelview"].write(M.T.astype("f4").tobytes())
    gl.prog["rot"].write(pose.R.T.astype("f4").tobytes())
    vao.render(moderngl.TRIANGLES)
    geom = np.frombuffer(fbo.read(components=4, attachment=0, dtype="f4"), dtype=np.float32)
    ids = np.frombuffer(fbo.read(components=2, attachment=1, dtype="i4"), dtype=np.int32)
    # GL rows start at the bottom; flip to image rows.
    geom = geom.reshape(H, W, 4)[::-1]
    ids = ids.reshape(H, W, 2)[::-1]
    return geom, ids


_lock = threading.Lock()
_instance: Renderer | None = None


def get_renderer() -> Renderer:
    """The process-wide renderer (created on first use; raises RendererUnavailable)."""
    global _instance
    with _lock:
        if _instance is None:
            _instance = Renderer()
            atexit.register(_instance.close)
        return _instance
