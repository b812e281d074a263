"""The compiled part of :mod:`latsim.plant.camera`: the painter's order of the boxes and the
polygons of their front faces in fixed-point pixels (numba, cached on disk).

Every frame stays byte-identical to the numpy / Python code these kernels replaced
(tests/plant/test_camera_frames.py pins 96 frames by SHA-256): the products that numpy
computes with ``matmul`` / ``einsum`` (BLAS, whose summation order no plain loop reproduces)
are still computed by the caller in numpy and passed in; the kernels do only what is exact
to reproduce element by element: comparisons, minima and maxima, the same scalar
expressions in the same order (no ``fastmath``, so numba neither reassociates nor
contracts into fused multiply-adds), ``np.rint`` as numpy's (round half to even), and the
same Sutherland-Hodgman clipping.

The kernels check nothing: the renderer validates its inputs before it gets here.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

Floats = npt.NDArray[np.float64]
Ints = npt.NDArray[np.int64]
Int32s = npt.NDArray[np.int32]
Bools = npt.NDArray[np.bool_]

MAX_VERTICES = 16
"""Room for one clipped face: 4 corners, at most one more per clipping plane (5 planes)."""

FACES = np.array(
    [
        [0, 1, 3, 2],  # -x
        [4, 6, 7, 5],  # +x
        [0, 4, 5, 1],  # -y
        [2, 3, 7, 6],  # +y
        [0, 2, 6, 4],  # -z
        [1, 5, 7, 3],  # +z
    ],
    dtype=np.int64,
)
"""Faces as corner indices in order around the face (same as ``camera._FACES``)."""


@njit(cache=True)
def draw_order(
    distance: Floats, layer: Ints, proj: Floats, cam: Floats, eps: float
) -> Ints:  # pragma: no cover - compiled
    """Painter's order of ``n`` boxes (see ``camera._draw_order``).

    :param distance: ``(n,)`` distance from the eye to each box (computed in numpy: its
        reduction's summation order).
    :param layer: ``(n,)`` drawing layers.
    :param proj: ``(n, 3, n, 8)`` corners of box k projected on owner o's axis a.
    :param cam: ``(n, 3)`` the eye projected on each owner's axes (``axes @ eye``).
    :param eps: the separation tolerance, metres.
    :returns: the box indices in drawing order.
    """
    n = distance.shape[0]
    lo = np.empty((n, 3, n))
    hi = np.empty((n, 3, n))
    for o in range(n):
        for a in range(3):
            for k in range(n):
                mn = proj[o, a, k, 0]
                mx = mn
                for c in range(1, 8):
                    v = proj[o, a, k, c]
                    if v < mn:
                        mn = v
                    if v > mx:
                        mx = v
                lo[o, a, k] = mn
                hi[o, a, k] = mx
    o_first = np.zeros((n, n), dtype=np.bool_)
    k_first = np.zeros((n, n), dtype=np.bool_)
    for o in range(n):
        for a in range(3):
            own_lo = lo[o, a, o]
            own_hi = hi[o, a, o]
            c = cam[o, a]
            for k in range(n):
                o_below = own_hi <= lo[o, a, k] + eps
                k_below = hi[o, a, k] <= own_lo + eps
                if (o_below and c >= lo[o, a, k] - eps) or (k_below and c <= hi[o, a, k] + eps):
                    o_first[o, k] = True
                if (o_below and c <= own_hi + eps) or (k_below and c >= own_lo - eps):
                    k_first[o, k] = True
    first = np.zeros((n, n), dtype=np.bool_)
    for p in range(n):
        for q in range(n):
            first[p, q] = o_first[p, q] or k_first[q, p]
    waiting = np.zeros(n, dtype=np.int64)
    edges = np.zeros((n, n), dtype=np.bool_)
    for p in range(n):
        for q in range(n):
            same = layer[p] == layer[q]
            edge = (first[p, q] and not first[q, p]) if same else layer[p] < layer[q]
            edges[p, q] = edge
            if edge:
                waiting[q] += 1
    done = np.zeros(n, dtype=np.bool_)
    order = np.empty(n, dtype=np.int64)
    for step in range(n):
        # the smallest (layer, -distance, index) among the ready boxes, else among all left
        best = -1
        for ready_only in (True, False):
            for b in range(n):
                if done[b] or (ready_only and waiting[b] != 0):
                    continue
                if (
                    best < 0
                    or layer[b] < layer[best]
                    or (layer[b] == layer[best] and -distance[b] < -distance[best])
                ):
                    best = b
            if best >= 0:
                break
        order[step] = best
        done[best] = True
        for q in range(n):
            if edges[best, q]:
                waiting[q] -= 1
    return order


@njit(cache=True)
def _project(
    x: float, y: float, z: float, fx: float, fy: float, cx: float, cy: float
) -> tuple[float, float]:  # pragma: no cover - compiled
    return x * fx / z + cx, y * fy / z + cy


@njit(cache=True)
def _clip_rect_edge(
    u: Floats, v: Floats, count: int, axis: int, bound: float, keep_below: bool
) -> int:  # pragma: no cover - compiled
    """One Sutherland-Hodgman pass in place over ``(u, v)[:count]``; the new count."""
    all_in = True
    inside = np.empty(count, dtype=np.bool_)
    for i in range(count):
        w = u[i] if axis == 0 else v[i]
        inside[i] = w <= bound if keep_below else w >= bound
        all_in = all_in and inside[i]
    if all_in:
        return count
    ou = np.empty(MAX_VERTICES)
    ov = np.empty(MAX_VERTICES)
    m = 0
    for i in range(count):
        j = (i + 1) % count
        a_in, b_in = inside[i], inside[j]
        if a_in:
            ou[m] = u[i]
            ov[m] = v[i]
            m += 1
        if a_in != b_in:
            s = (bound - u[i]) / (u[j] - u[i]) if axis == 0 else (bound - v[i]) / (v[j] - v[i])
            ou[m] = u[i] + s * (u[j] - u[i])
            ov[m] = v[i] + s * (v[j] - v[i])
            m += 1
    for i in range(m):
        u[i] = ou[i]
        v[i] = ov[i]
    return m


COVER_MARGIN_PX = 4
"""A polygon covers the image if it contains the image grown by this much on every side:
its anti-aliased edges then touch no pixel, and filling it paints every pixel its colour."""


@njit(cache=True)
def _covers(pts: Int32s, k: int, m: int, width: int, height: int) -> bool:  # pragma: no cover
    """Whether polygon *k* (``m`` fixed-point vertices, convex) strictly contains the image
    rectangle grown by :data:`COVER_MARGIN_PX` (every corner on the same side of every edge)."""
    lo = -COVER_MARGIN_PX * 16
    corners_u = (lo, (width - 1 + COVER_MARGIN_PX) * 16)
    corners_v = (lo, (height - 1 + COVER_MARGIN_PX) * 16)
    positive = 0
    negative = 0
    for i in range(m):
        j = (i + 1) % m
        au, av = np.int64(pts[k, i, 0]), np.int64(pts[k, i, 1])
        eu, ev = np.int64(pts[k, j, 0]) - au, np.int64(pts[k, j, 1]) - av
        for cu in corners_u:
            for cv in corners_v:
                cross = eu * (cv - av) - ev * (cu - au)
                if cross > 0:
                    positive += 1
                elif cross < 0:
                    negative += 1
                else:
                    return False
    return positive == 0 or negative == 0


@njit(cache=True)
def face_polygons(
    cam: Floats,
    visible: Bools,
    order: Ints,
    near: float,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    lo_u: float,
    lo_v: float,
    hi_u: float,
    hi_v: float,
    width: int,
    height: int,
    pts: Int32s,
    counts: Ints,
    faces: Ints,
) -> int:  # pragma: no cover - compiled
    """The front faces of the boxes in drawing order as fixed-point polygons (1/16 px).

    A face whose four corners are in front of the near plane and inside the guard band
    ``lo <= (u, v) <= hi`` is its projected corners; any other front face is clipped in the
    camera frame to ``z >= near``, projected, and clipped to the guard band (nothing if
    fewer than 3 vertices remain).

    :param cam: ``(B, 8, 3)`` box corners in the camera frame.
    :param visible: ``(B, 6)`` front faces.
    :param order: the boxes in drawing order.
    :param pts: out, ``(6 B, MAX_VERTICES, 2)`` polygon vertices.
    :param counts: out, ``(6 B,)`` vertex count of each polygon.
    :param faces: out, ``(6 B,)`` ``6 b + f`` of each polygon's face.
    :returns: the number of polygons written, less the ones before the last polygon that
        covers the whole image (see :func:`_covers`): that one is then the first, with
        ``counts[0]`` negated (-4 for a quad), and can be drawn as a plain fill.
    """
    nb = cam.shape[0]
    inside = np.empty((nb, 8), dtype=np.bool_)
    uv = np.empty((nb, 8, 2))
    for b in range(nb):
        for c in range(8):
            z = cam[b, c, 2]
            ok = z >= near
            if ok:
                pu, pv = _project(cam[b, c, 0], cam[b, c, 1], z, fx, fy, cx, cy)
                uv[b, c, 0] = pu
                uv[b, c, 1] = pv
                ok = pu >= lo_u and pv >= lo_v and pu <= hi_u and pv <= hi_v
            inside[b, c] = ok
    px = np.empty((MAX_VERTICES, 3))
    u = np.empty(MAX_VERTICES)
    v = np.empty(MAX_VERTICES)
    count = 0
    for b in order:
        for f in range(6):
            if not visible[b, f]:
                continue
            simple = True
            for i in range(4):
                simple = simple and inside[b, FACES[f, i]]
            if simple:
                for i in range(4):
                    c = FACES[f, i]
                    pts[count, i, 0] = np.int32(np.rint(uv[b, c, 0] * 16))
                    pts[count, i, 1] = np.int32(np.rint(uv[b, c, 1] * 16))
                counts[count] = 4
                faces[count] = 6 * b + f
                count = _keep(pts, counts, faces, count, width, height)
                continue
            # near plane (Sutherland-Hodgman in the camera frame)
            all_front = True
            for i in range(4):
                all_front = all_front and cam[b, FACES[f, i], 2] >= near
            m = 0
            if all_front:
                for i in range(4):
                    c = FACES[f, i]
                    px[m, 0], px[m, 1], px[m, 2] = cam[b, c, 0], cam[b, c, 1], cam[b, c, 2]
                    m += 1
            else:
                for i in range(4):
                    a = FACES[f, i]
                    e = FACES[f, (i + 1) % 4]
                    a_in = cam[b, a, 2] >= near
                    b_in = cam[b, e, 2] >= near
                    if a_in:
                        px[m, 0], px[m, 1], px[m, 2] = cam[b, a, 0], cam[b, a, 1], cam[b, a, 2]
                        m += 1
                    if a_in != b_in:
                        s = (near - cam[b, a, 2]) / (cam[b, e, 2] - cam[b, a, 2])
                        px[m, 0] = cam[b, a, 0] + s * (cam[b, e, 0] - cam[b, a, 0])
                        px[m, 1] = cam[b, a, 1] + s * (cam[b, e, 1] - cam[b, a, 1])
                        px[m, 2] = near
                        m += 1
            if m < 3:
                continue
            for i in range(m):
                u[i], v[i] = _project(px[i, 0], px[i, 1], px[i, 2], fx, fy, cx, cy)
            m = _clip_rect_edge(u, v, m, 0, lo_u, False)
            if m > 0:
                m = _clip_rect_edge(u, v, m, 0, hi_u, True)
            if m > 0:
                m = _clip_rect_edge(u, v, m, 1, lo_v, False)
            if m > 0:
                m = _clip_rect_edge(u, v, m, 1, hi_v, True)
            if m < 3:
                continue
            for i in range(m):
                pts[count, i, 0] = np.int32(np.rint(u[i] * 16))
                pts[count, i, 1] = np.int32(np.rint(v[i] * 16))
            counts[count] = m
            faces[count] = 6 * b + f
            count = _keep(pts, counts, faces, count, width, height)
    return count


@njit(cache=True)
def _keep(
    pts: Int32s, counts: Ints, faces: Ints, k: int, width: int, height: int
) -> int:  # pragma: no cover - compiled
    """Keep polygon *k* just written; the new polygon count. A polygon that covers the
    image hides every one before it: it moves to slot 0, marked by a negated count."""
    m = counts[k]
    if not _covers(pts, k, m, width, height):
        return k + 1
    if k > 0:
        for i in range(m):
            pts[0, i, 0] = pts[k, i, 0]
            pts[0, i, 1] = pts[k, i, 1]
        faces[0] = faces[k]
    counts[0] = -m
    return 1
