"""The eye-in-hand camera renderer and the QR-code monitor."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from latsim.errors import ConfigError, DataError
from latsim.geometry.so3 import so3_exp
from latsim.plant.camera import (
    Box,
    CameraParams,
    CameraRenderer,
    QRMonitor,
    _BoxArrays,
    _draw_order,
    held_stud_box,
    lap_joint_scene,
    parse_qr_time,
    qr_time_text,
    render_qr_monitor,
)

BACKGROUND = (45, 45, 45)


def look_at(eye: tuple[float, ...], target: tuple[float, ...], up: tuple[float, ...]) -> np.ndarray:
    """Camera pose (OpenCV axes: x right, y down, z forward) at *eye* looking at *target*."""
    e = np.array(eye, dtype=float)
    z = np.array(target, dtype=float) - e
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack((x, np.cross(z, x), z), axis=1)
    T[:3, 3] = e
    return T


ABOVE_SLOT = look_at((0.15, 0.2, 0.25), (-0.1, 0.0, -0.03), (0.0, 0.0, 1.0))


def renderer(scene: tuple[Box, ...], seed: int = 0, **changes: object) -> CameraRenderer:
    return CameraRenderer(CameraParams(**changes), scene, np.random.default_rng(seed))  # type: ignore[arg-type]


def shaded(color: tuple[int, int, int], normal: tuple[float, float, float]) -> np.ndarray:
    p = CameraParams()
    lit = max(0.0, float(np.dot(normal, p.light_direction)))
    return np.array(color) * (p.ambient + (1.0 - p.ambient) * lit)


def test_image_is_bgr_uint8_320_by_240() -> None:
    image = renderer(lap_joint_scene()).render(ABOVE_SLOT)
    assert image.shape == (240, 320, 3)
    assert image.dtype == np.uint8


def test_default_intrinsics_are_the_d435_320x240_colour_stream() -> None:
    p = CameraParams()
    assert p.principal_point() == (159.5, 119.5)
    assert p.horizontal_fov_deg() == pytest.approx(55.2, abs=0.1)
    np.testing.assert_allclose(p.camera_matrix()[0], [306.2, 0.0, 159.5])


def test_projection_follows_the_pinhole_model() -> None:
    r = renderer(())
    uv = r.project(np.eye(4), [[0.0, 0.0, 1.0], [0.1, -0.05, 0.5], [0.0, 0.0, -1.0]])
    np.testing.assert_allclose(uv[0], [159.5, 119.5])
    np.testing.assert_allclose(uv[1], [159.5 + 306.2 * 0.2, 119.5 - 305.3 * 0.1])
    assert np.all(np.isnan(uv[2]))


def test_a_box_in_front_is_drawn_with_its_flat_shade() -> None:
    color = (200, 100, 50)
    box = Box((0.0, 0.0, 1.0), (0.2, 0.2, 0.2), None, color)
    image = renderer((box,)).render(np.eye(4), effects=False)
    # Camera at the origin looking along world +z sees the box's -z face.
    np.testing.assert_allclose(image[120, 160], shaded(color, (0.0, 0.0, -1.0)), atol=1.0)
    # The face spans 0.2 m at 0.9 m: +-34 px around the centre; outside is background.
    assert tuple(image[120, 160 + 40]) == BACKGROUND
    assert tuple(image[120 + 40, 160]) == BACKGROUND


def test_a_box_behind_the_camera_is_not_drawn() -> None:
    box = Box((0.0, 0.0, -1.0), (0.5, 0.5, 0.5), None, (255, 255, 255))
    image = renderer((box,)).render(np.eye(4), effects=False)
    assert np.all(image == np.array(BACKGROUND, dtype=np.uint8))


def test_a_box_through_the_near_plane_is_clipped_not_wrapped() -> None:
    # To the camera's right, from 0.5 m behind to 0.5 m in front: its -x face is seen
    # only in front of the camera, i.e. only in the right half of the image.
    box = Box((0.2, 0.0, 0.0), (0.1, 0.1, 1.0), None, (255, 255, 255))
    image = renderer((box,)).render(np.eye(4), effects=False)
    drawn = np.any(image != np.array(BACKGROUND, dtype=np.uint8), axis=2)
    assert drawn[:, 200:].any()
    assert not drawn[:, :160].any()


def test_a_near_box_hides_a_far_box_whatever_the_scene_order() -> None:
    far = Box((0.0, 0.0, 2.0), (1.0, 1.0, 0.1), None, (0, 0, 255))
    near = Box((0.0, 0.0, 1.0), (0.1, 0.1, 0.1), None, (0, 255, 0))
    a = renderer((far, near)).render(np.eye(4), effects=False)
    b = renderer((near, far)).render(np.eye(4), effects=False)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(a[120, 160], shaded((0, 255, 0), (0.0, 0.0, -1.0)), atol=1.0)


def test_stacked_boxes_are_ordered_by_their_separating_plane() -> None:
    # A wide low slab and a small block on top, seen obliquely from above: the block's
    # near centre is farther from the camera than the slab's closest point, so distance
    # alone would draw the slab over the block's side.
    slab = Box((0.0, 0.0, -0.05), (1.0, 1.0, 0.1), None, (0, 0, 200))
    block = Box((0.0, 0.0, 0.05), (0.1, 0.1, 0.1), None, (0, 200, 0))
    T = look_at((0.6, 0.0, 0.3), (0.0, 0.0, 0.05), (0.0, 0.0, 1.0))
    r = renderer((slab, block))
    image = r.render(T, effects=False)
    u, v = r.project(T, [[0.05, 0.0, 0.03]])[0]  # a point on the block's +x side face
    np.testing.assert_allclose(
        image[round(v), round(u)], shaded((0, 200, 0), (1.0, 0.0, 0.0)), atol=1.0
    )
    np.testing.assert_array_equal(image, renderer((block, slab)).render(T, effects=False))


def test_moving_the_camera_changes_the_image() -> None:
    r = renderer(lap_joint_scene())
    moved = ABOVE_SLOT.copy()
    moved[:3, 3] += (0.01, 0.0, 0.0)
    a = r.render(ABOVE_SLOT, effects=False)
    b = r.render(moved, effects=False)
    assert np.any(a != b, axis=2).mean() > 0.02  # a 1 cm move shifts the stud's edges
    np.testing.assert_array_equal(a, r.render(ABOVE_SLOT, effects=False))


def test_the_held_stud_enters_the_image_as_it_moves() -> None:
    r = renderer(lap_joint_scene())
    T_stud = np.eye(4)
    T_stud[:3, 3] = (-0.05, 0.0, 0.05)
    with_stud = r.render(ABOVE_SLOT, (held_stud_box(T_stud, length_m=0.1),), effects=False)
    without = r.render(ABOVE_SLOT, effects=False)
    assert np.abs(with_stud.astype(int) - without.astype(int)).mean() > 1.0
    corners = held_stud_box(T_stud, length_m=0.1).corners()
    np.testing.assert_allclose(corners.min(axis=0), [-0.0725, -0.0475, 0.05])
    np.testing.assert_allclose(corners.max(axis=0), [-0.0275, 0.0475, 0.15])


def test_effects_are_deterministic_given_the_seed_and_small() -> None:
    scene = lap_joint_scene()
    a, b, c = renderer(scene, seed=3), renderer(scene, seed=3), renderer(scene, seed=4)
    frames_a = [a.render(ABOVE_SLOT) for _ in range(3)]
    frames_b = [b.render(ABOVE_SLOT) for _ in range(3)]
    frames_c = [c.render(ABOVE_SLOT) for _ in range(3)]
    for fa, fb, fc in zip(frames_a, frames_b, frames_c, strict=True):
        np.testing.assert_array_equal(fa, fb)
        assert not np.array_equal(fa, fc)
    assert not np.array_equal(frames_a[0], frames_a[1])  # jitter and noise change per frame
    clean = a.render(ABOVE_SLOT, effects=False).astype(float)
    diff = frames_a[0].astype(float) - clean
    assert 0.5 < diff.std() < 10.0
    assert abs(diff.mean()) < 15.0


def test_qr_monitor_image_decodes_to_the_displayed_time() -> None:
    r = renderer(lap_joint_scene())
    T = look_at((0.5, 0.3, 0.3), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    tilted = QRMonitor.in_front_of(T, 0.4)
    monitor = QRMonitor(tilted.center, tilted.rotation_matrix() @ so3_exp(np.array([0, 0.4, 0.2])))
    image = render_qr_monitor(r, T, monitor, 1234.567891)
    assert image.shape == (240, 320, 3)
    text, _, _ = cv2.QRCodeDetector().detectAndDecode(image)
    assert text == "1234.567891"
    assert parse_qr_time(text) == pytest.approx(1234.567891, abs=1e-9)


def test_a_monitor_facing_away_shows_no_code() -> None:
    r = renderer(())
    T = np.eye(4)
    front = QRMonitor.in_front_of(T, 0.4)
    away = QRMonitor(front.center, front.rotation_matrix() @ so3_exp(np.array([0.0, np.pi, 0.0])))
    image = render_qr_monitor(r, T, away, 1.0, effects=False)
    assert np.all(image == np.array(BACKGROUND, dtype=np.uint8))


def test_qr_time_text_round_trips_to_the_microsecond() -> None:
    for t in (0.0, 0.082, 12.3456789, 86400.000001):
        assert parse_qr_time(qr_time_text(t)) == pytest.approx(t, abs=5e-7)
    with pytest.raises(DataError, match="time in seconds"):
        parse_qr_time("hello")


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: Box((0, 0, 0), (0.1, 0.0, 0.1)), "size"),
        (lambda: Box((0, 0, 0), (0.1, 0.1, 0.1), None, (0, 0, 300)), "color"),
        (lambda: Box((0, 0, 0), (0.1, 0.1, 0.1), np.diag([1.0, 1.0, -1.0])), "rotation"),
        (lambda: Box((0, 0, 0), (0.1, 0.1, 0.1), 2.0 * np.eye(3)), "rotation"),
        (lambda: CameraParams(width=0), "width"),
        (lambda: CameraParams(fx=-1.0), "fx"),
        (lambda: CameraParams(noise_std=-1.0), "noise_std"),
        (lambda: lap_joint_scene(slot_depth_m=0.05), "slot_depth_m"),
        (lambda: lap_joint_scene(slot_length_m=1.0), "slot_length_m"),
    ],
)
def test_bad_values_raise_config_error(make: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        make()  # type: ignore[operator]


def test_lap_joint_scene_builds_the_slot_from_its_parameters() -> None:
    scene = lap_joint_scene(end_top_center=(1.0, 2.0, 0.5))
    floor, solid, slot_floor, wall_a, wall_b = scene
    assert floor.layer == -1
    assert solid.size == pytest.approx((0.65, 0.095, 0.045))
    assert slot_floor.size == pytest.approx((0.15, 0.095, 0.0225))
    assert slot_floor.center == pytest.approx((0.925, 2.0, 0.5 - 0.03375))
    assert wall_a.size == pytest.approx((0.15, 0.024, 0.0225))
    assert {round(w.center[1] - 2.0, 6) for w in (wall_a, wall_b)} == {-0.0355, 0.0355}
    lap = lap_joint_scene(slot_width_m=0.2)  # wider than the stud: no side walls
    assert len(lap) == 3


# -- the renderer's fast paths against the straightforward computations they replace --------


def reference_draw_order(boxes: _BoxArrays, eye: np.ndarray) -> list[int]:
    """The painter's order written with whole-matrix NumPy steps (the renderer's first
    implementation): the same separation tests, then a topological sort."""
    n = len(boxes)
    local = (boxes.axes @ (eye - boxes.center)[:, :, None])[:, :, 0]
    distance = np.linalg.norm(np.maximum(np.abs(local) - boxes.half, 0.0), axis=1).tolist()
    layer = boxes.layer.tolist()
    if n == 1:
        return [0]
    proj = (boxes.axes.reshape(3 * n, 3) @ boxes.corners.reshape(8 * n, 3).T).reshape(n, 3, n, 8)
    lo, hi = proj.min(axis=3), proj.max(axis=3)
    diag = np.arange(n)
    own_lo, own_hi = lo[diag, :, diag][:, :, None], hi[diag, :, diag][:, :, None]
    cam = (boxes.axes @ eye)[:, :, None]
    eps = 1e-7
    o_below, k_below = own_hi <= lo + eps, hi <= own_lo + eps
    o_first = np.any((o_below & (cam >= lo - eps)) | (k_below & (cam <= hi + eps)), axis=1)
    k_first = np.any((o_below & (cam <= own_hi + eps)) | (k_below & (cam >= own_lo - eps)), axis=1)
    first = o_first | k_first.T
    first &= ~first.T
    layers = boxes.layer
    first = np.where(layers[:, None] == layers[None, :], first, layers[:, None] < layers[None, :])
    np.fill_diagonal(first, False)
    waiting = first.sum(axis=0).tolist()
    successors = [np.flatnonzero(row).tolist() for row in first]
    remaining = set(range(n))
    order: list[int] = []
    while remaining:
        ready = [b for b in remaining if waiting[b] == 0] or list(remaining)
        b = min(ready, key=lambda k: (layer[k], -distance[k], k))
        order.append(b)
        remaining.discard(b)
        for q in successors[b]:
            waiting[q] -= 1
    return order


def random_boxes(rng: np.random.Generator, n: int) -> list[Box]:
    """Boxes that often touch or stack (snapped positions), some rotated, on three layers."""
    boxes = []
    for _ in range(n):
        center = tuple((rng.integers(-4, 5, 3) * 0.05).tolist())
        size = tuple((rng.integers(1, 4, 3) * 0.05).tolist())
        rotation = None if rng.random() < 0.6 else so3_exp(rng.normal(0.0, 1.0, 3))
        layer = int(rng.choice([-1, 0, 0, 0, 1]))
        boxes.append(Box(center, size, rotation, (100, 150, 200), layer))
    return boxes


def test_draw_order_equals_the_whole_matrix_reference() -> None:
    rng = np.random.default_rng(7)
    light = np.array(CameraParams().light_direction)
    scenes = [list(lap_joint_scene()), list(lap_joint_scene(yaw_rad=0.4))]
    scenes += [random_boxes(rng, int(rng.integers(1, 9))) for _ in range(150)]
    for scene in scenes:
        boxes = _BoxArrays(scene, light, 0.45)
        for _ in range(4):
            eye = rng.normal(0.0, 0.6, 3)
            assert _draw_order(boxes, eye) == reference_draw_order(boxes, eye)


def same_floats(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("static", [lap_joint_scene(), ()])
def test_moved_dynamic_boxes_equal_boxes_built_afresh(static: tuple[Box, ...]) -> None:
    light = np.array(CameraParams().light_direction)
    rotation = so3_exp(np.array([0.1, -0.2, 0.3]))
    first = [
        Box((0.0, 0.0, 0.1), (0.045, 0.095, 0.4)),
        Box((0.1, 0.0, 0.2), (0.1, 0.1, 0.1), rotation),
    ]
    moving = _BoxArrays(first, light, 0.45)
    static_arrays = _BoxArrays(static, light, 0.45)
    template = static_arrays.merged(moving) if static else moving
    rng = np.random.default_rng(1)
    for _ in range(5):
        moved = [Box(tuple(rng.normal(0.0, 0.2, 3).tolist()), b.size, b.rotation) for b in first]
        centers = np.array([b.center for b in moved], dtype=np.float64)
        got = moving.moved(centers, static_arrays, template)
        fresh = _BoxArrays(moved, light, 0.45)
        want = static_arrays.merged(fresh) if static else fresh
        for name in ("axes", "center", "half", "layer", "corners", "normals", "face_centers"):
            assert same_floats(getattr(got, name), getattr(want, name)), name
        assert got.axes.strides == want.axes.strides  # the same memory layout for BLAS
        assert got.colors == want.colors


def test_a_renderer_reusing_the_held_stud_draws_what_a_fresh_one_draws() -> None:
    scene = lap_joint_scene()
    warm = renderer(scene)
    rng = np.random.default_rng(2)
    for k in range(12):
        T_stud = np.eye(4)
        T_stud[:3, 3] = (-0.05 + 0.01 * k, rng.normal(0.0, 0.01), 0.06 - 0.005 * k)
        if k == 6:  # a rotated stud (another shape key), then back to the upright one
            T_stud[:3, :3] = so3_exp(np.array([0.0, 0.0, 0.3]))
        dynamic = (held_stud_box(T_stud, length_m=0.2),)
        T = ABOVE_SLOT.copy()
        T[:3, 3] += rng.normal(0.0, 0.02, 3)
        np.testing.assert_array_equal(
            warm.render(T, dynamic, effects=False),
            renderer(scene).render(T, dynamic, effects=False),
        )


def reference_clip_near(points: list[list[float]], near: float) -> list[list[float]]:
    out: list[list[float]] = []
    for i in range(len(points)):
        a, b = points[i], points[(i + 1) % len(points)]
        if a[2] >= near:
            out.append(a)
        if (a[2] >= near) != (b[2] >= near):
            s = (near - a[2]) / (b[2] - a[2])
            out.append([a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]), near])
    return out


def reference_clip_rect(
    points: list[tuple[float, float]], lo: tuple[float, float], hi: tuple[float, float]
) -> list[tuple[float, float]]:
    edges = ((0, lo[0], False), (0, hi[0], True), (1, lo[1], False), (1, hi[1], True))
    for axis, bound, keep_below in edges:
        out: list[tuple[float, float]] = []
        for i in range(len(points)):
            a, b = points[i], points[(i + 1) % len(points)]
            a_in = a[axis] <= bound if keep_below else a[axis] >= bound
            b_in = b[axis] <= bound if keep_below else b[axis] >= bound
            if a_in:
                out.append(a)
            if a_in != b_in:
                s = (bound - a[axis]) / (b[axis] - a[axis])
                out.append((a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])))
        points = out
    return points


def reference_draw(r: CameraRenderer, T: np.ndarray, dynamic: tuple[Box, ...]) -> np.ndarray:
    """The frame without effects as the renderer drew it in Python (before the compiled
    polygons): every front face in painter's order, anti-aliased by OpenCV; faces that
    leave the guard band or cross the near plane clipped edge by edge."""
    p = r.params
    light = np.array(p.light_direction)
    scene = [*r._static_boxes, *dynamic]
    image = np.empty((p.height, p.width, 3), np.uint8)
    image[:] = p.background
    if not scene:
        return image
    boxes = _BoxArrays(scene, light, p.ambient)
    R, eye = T[:3, :3], T[:3, 3]
    visible = np.einsum("bfi,bfi->bf", boxes.normals, boxes.face_centers - eye) < 0.0
    cam = (boxes.corners - eye) @ R
    cx, cy = p.principal_point()
    lo, hi = (-p.width, -p.height), (2.0 * p.width, 2.0 * p.height)
    for b in reference_draw_order(boxes, eye):
        for f, face in enumerate(FACES):
            if not visible[b, f]:
                continue
            polygon = reference_clip_near(cam[b, face].tolist(), p.near_m)
            if len(polygon) < 3:
                continue
            uv = [(p.fx * x / z + cx, p.fy * y / z + cy) for x, y, z in polygon]
            uv = reference_clip_rect(uv, lo, hi)
            if len(uv) < 3:
                continue
            pts = np.asarray(np.rint(np.array(uv) * 16), dtype=np.int32)
            cv2.fillConvexPoly(image, pts, boxes.colors[b][f], cv2.LINE_AA, 4)
    return image


FACES = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]


def test_compiled_polygons_draw_what_clipping_every_face_in_python_draws() -> None:
    """The kernel's polygons (unclipped quads, faces cut by the near plane and the guard
    band, a floor that covers the image painted as a plain copy) against the Python path."""
    rng = np.random.default_rng(11)
    scenes = [lap_joint_scene(), lap_joint_scene(yaw_rad=0.4), ()]
    scenes += [tuple(random_boxes(rng, int(rng.integers(1, 7)))) for _ in range(12)]
    covered = 0
    for k, scene in enumerate(scenes):
        r = renderer(scene)
        for _ in range(8):
            if k < 2:  # above the slot, near enough that boxes cross the near plane
                T = ABOVE_SLOT.copy()
                T[:3, 3] = rng.normal(0.0, 0.12, 3) + np.array((0.05, 0.05, 0.1))
            else:
                T = look_at(tuple(rng.normal(0.0, 0.5, 3)), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
            T_stud = np.eye(4)
            T_stud[:3, 3] = rng.normal(0.0, 0.1, 3)
            dynamic = (held_stud_box(T_stud, length_m=0.3),) if rng.random() < 0.7 else ()
            got = r.render(T, dynamic, effects=False)
            want = reference_draw(r, T, dynamic)
            covered += int(r._polygons is not None and r._polygons[1][0] < 0)
            np.testing.assert_array_equal(got, want)
    assert covered >= 8  # the floor-covers-the-image path was taken


@pytest.mark.parametrize("beyond_px", [-2.5, -0.6, 0.0, 0.4, 1.3, 2.2, 3.1, 3.9, 4.6, 6.0])
def test_a_face_just_larger_than_the_image_is_drawn_as_opencv_draws_it(beyond_px: float) -> None:
    """A square seen from straight above, its edges *beyond_px* outside the image border:
    a plain copy only where the anti-aliased edges cannot reach a pixel."""
    p = CameraParams()
    height = 0.5
    half_u = (p.width - 1 + beyond_px - p.cx) * height / p.fx  # type: ignore[operator]
    half_v = (p.height - 1 + beyond_px - p.cy) * height / p.fy  # type: ignore[operator]
    scene = (Box((0.0, 0.0, -0.005), (2 * half_u, 2 * half_v, 0.01), color=(90, 100, 110)),)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking down, image x along world x
    T[:3, 3] = (0.0, 0.0, height)
    r = renderer(scene)
    np.testing.assert_array_equal(r.render(T, effects=False), reference_draw(r, T, ()))


@pytest.mark.parametrize("noise_std", [2.5, 0.4, 90.0, 400.0])
def test_noise_field_is_the_rounded_scaled_normals_split_by_sign(noise_std: float) -> None:
    p = CameraParams(noise_std=noise_std)
    positive, negative = CameraRenderer(p, (), np.random.default_rng(5))._noise_field()
    shape = (p.height + 64, p.width + 64, 3)
    field = np.rint(np.random.default_rng(5).standard_normal(shape, dtype=np.float32) * noise_std)
    field = np.clip(field, -255, 255)
    for got, want in ((positive, np.maximum(field, 0)), (negative, np.maximum(-field, 0))):
        assert got.dtype == np.uint8
        assert got.flags["C_CONTIGUOUS"]
        np.testing.assert_array_equal(got, want.astype(np.uint8))
    if noise_std > 100.0:
        assert positive.max() == 255
        assert negative.max() == 255


def test_held_stud_boxes_equal_freshly_validated_boxes_frame_after_frame() -> None:
    rng = np.random.default_rng(5)
    for k in range(20):
        T = np.eye(4)
        if k % 2:  # a few rotated studs, each seen twice (the validated one is reused)
            T[:3, :3] = so3_exp(np.array([0.0, 0.0, 0.1 * (k % 4)]))
        T[:3, 3] = rng.normal(size=3)
        box = held_stud_box(T, length_m=0.3)
        center = T[:3, 3] + T[:3, :3] @ np.array([0.0, 0.0, 0.15])
        assert box == Box(tuple(center.tolist()), (0.045, 0.095, 0.3), T[:3, :3], (110, 165, 205))
    skewed = np.eye(4)
    skewed[0, 1] = 0.5
    for _ in range(2):
        with pytest.raises(ConfigError, match="rotation"):
            held_stud_box(skewed)
