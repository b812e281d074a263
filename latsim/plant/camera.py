"""The eye-in-hand camera: a cheap pinhole render of boxes, and a QR-code monitor.

The paper's camera is an Intel RealSense D435 colour stream at 320x240, 60 Hz, used through
HOG features (paper, "Vision"). HOG sees edges, so the render is what gives edges: flat
shaded boxes (the fixed stud with its slot, the held stud, a floor) drawn far to near
(painter's algorithm) with anti-aliased polygon edges, then per-frame lighting jitter and
pixel noise (reference/plant-model.md §5). Rolling shutter, lens distortion (<= 1.5 % on
the D435, and zero in the factory intrinsics quoted below) and motion blur are not
modelled.

Conventions: the camera frame is OpenCV's (x right, y down, z forward); a camera pose is
``T_wc``, the pose of the camera in the world (4x4, or a pair ``(R, p)``). Images are BGR
``uint8`` of shape ``(height, width, 3)``.

Painter's algorithm by box: a convex box's front faces never overlap each other, so it is
enough to order whole boxes. Boxes are drawn by increasing ``layer`` (the floor is on -1),
and within a layer a box is drawn before any box on the camera's side of a plane that
separates them (a face plane of either box); the rest by distance, far first. This is
exact for boxes that do not interpenetrate and are separated by a face plane, which holds
for the adjacent and stacked boxes of the lap joint and for a held stud that is not inside
the timber.

The order and the clipped fixed-point polygons of the front faces come from compiled
kernels (:mod:`latsim.plant._camera_kernel`, numba, cached on disk; :func:`compile_kernels`
before forking); the products numpy computes with BLAS stay in numpy, so every frame is
byte-identical to the Python path (tests/plant/test_camera_frames.py). A face that covers
the whole image with its edges well outside it (the floor seen from above) is painted as a
copy of a one-colour image, which is what OpenCV's anti-aliased fill of it paints.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import cv2
import numpy as np
import numpy.typing as npt

from latsim.chunk import FloatArray
from latsim.errors import ConfigError, DataError
from latsim.geometry.se3 import PoseLike, as_se3
from latsim.plant import _camera_kernel as _kernel

IntArray = npt.NDArray[np.int64]
UInt8Array = npt.NDArray[np.uint8]
"""A BGR image, ``(height, width, 3)`` ``uint8``."""

Vector3 = tuple[float, float, float]
Color = tuple[int, int, int]
Point2 = tuple[float, float]
RotationLike = tuple[float, ...] | FloatArray | None
"""A 3x3 rotation as an array, as 9 row-major floats, or None for the identity."""

# Corner i of a box has local coordinates signs[i] * size / 2.
_SIGNS: Final = np.array(
    [[sx, sy, sz] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0) for sz in (-1.0, 1.0)]
)
# Faces as corner indices in order around the face, and their outward normals (box frame).
_FACES: Final = np.array(
    [
        [0, 1, 3, 2],  # -x
        [4, 6, 7, 5],  # +x
        [0, 4, 5, 1],  # -y
        [2, 3, 7, 6],  # +y
        [0, 2, 6, 4],  # -z
        [1, 5, 7, 3],  # +z
    ]
)
_NORMALS: Final = np.array(
    [[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0], [0, 1.0, 0], [0, 0, -1.0], [0, 0, 1.0]]
)
_SHIFT: Final[int] = 4
"""Fractional bits of the polygon vertices given to OpenCV (1/16 px precision)."""
_NOISE_PAD: Final[int] = 64
"""The pixel-noise field is this much larger than the image; each frame uses a random window."""


def _vector3(owner: str, name: str, value: object) -> Vector3:
    try:
        items = tuple(float(v) for v in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{owner}.{name} must be 3 numbers, got {value!r}") from exc
    if len(items) != 3 or not all(math.isfinite(v) for v in items):
        raise ConfigError(f"{owner}.{name} must be 3 finite numbers, got {value!r}")
    return items


def _color(owner: str, value: object) -> Color:
    try:
        items = tuple(int(v) for v in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{owner}.color must be 3 integers (b, g, r), got {value!r}") from exc
    if len(items) != 3 or not all(0 <= v <= 255 for v in items):
        raise ConfigError(f"{owner}.color must be 3 integers in 0..255 (b, g, r), got {value!r}")
    return items


def _rotation(owner: str, value: RotationLike) -> tuple[float, ...] | None:
    if value is None:
        return None
    try:
        flat = np.asarray(value, dtype=np.float64).reshape(9).tolist()
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{owner}.rotation must be a 3x3 matrix or None, got {value!r}") from exc
    if not math.isfinite(sum(flat)):
        raise ConfigError(f"{owner}.rotation must be finite, got {flat}")
    a, b, c = flat[0:3], flat[3:6], flat[6:9]
    gram = ((a, a, 1.0), (b, b, 1.0), (c, c, 1.0), (a, b, 0.0), (a, c, 0.0), (b, c, 0.0))
    orthonormal = all(
        abs(u[0] * v[0] + u[1] * v[1] + u[2] * v[2] - want) <= 1e-6 for u, v, want in gram
    )
    det = (
        a[0] * (b[1] * c[2] - b[2] * c[1])
        - a[1] * (b[0] * c[2] - b[2] * c[0])
        + a[2] * (b[0] * c[1] - b[1] * c[0])
    )
    if not orthonormal or det < 0.0:
        raise ConfigError(f"{owner}.rotation must be a rotation matrix (R R^T = I, det +1)")
    return tuple(flat)


@dataclass(frozen=True, slots=True)
class Box:
    """A flat-shaded box of the scene.

    :param center: centre in the world, metres.
    :param size: full extents along the box's own x, y, z axes, metres, each > 0.
    :param rotation: box-to-world rotation (3x3, stored row-major as 9 floats), or None for
        axis-aligned.
    :param color: base colour ``(b, g, r)`` before shading, 0..255.
    :param layer: drawing layer; lower layers are drawn first (the floor uses -1).
    """

    center: Vector3
    size: Vector3
    rotation: RotationLike = None
    color: Color = (128, 128, 128)
    layer: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vector3("Box", "center", self.center))
        size = _vector3("Box", "size", self.size)
        if min(size) <= 0.0:
            raise ConfigError(f"Box.size must be > 0 along every axis, got {size}")
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "rotation", _rotation("Box", self.rotation))
        object.__setattr__(self, "color", _color("Box", self.color))
        object.__setattr__(self, "layer", int(self.layer))

    def rotation_matrix(self) -> FloatArray:
        """The box-to-world rotation as a new 3x3 array."""
        if self.rotation is None:
            return np.eye(3)
        return np.array(self.rotation, dtype=np.float64).reshape(3, 3)

    def corners(self) -> FloatArray:
        """The 8 corners in the world, shape ``(8, 3)``."""
        local = _SIGNS * (np.array(self.size) / 2.0)
        return np.asarray(local @ self.rotation_matrix().T + np.array(self.center))


@dataclass(frozen=True, slots=True)
class CameraParams:
    """Intrinsics, timing and image effects of the simulated eye-in-hand camera.

    :param width: image width in pixels: 320 (paper, "Vision").
    :param height: image height in pixels: 240 (paper).
    :param frame_rate_hz: 60 (paper: "a nominal frame rate of 60 Hz").
    :param fx: focal length in pixels along x. 306.2 px: the factory intrinsics of a D435
        colour stream at 320x240 (``rs-enumerate-devices -c`` dump in librealsense issue
        #4050: fx 306.20, fy 305.32, ppx 157.13, ppy 118.89). The 4:3 modes crop the
        16:9 sensor, so the horizontal field of view is 55 deg, not the sensor's 69.4 deg
        (which would give fx = 231 px only if 320 px spanned the full 16:9 width).
    :param fy: focal length in pixels along y: 305.3 (same source).
    :param cx: principal point x in pixels; default the image centre ``(width - 1) / 2``
        (the unit above has 157.1: a per-unit calibration value).
    :param cy: principal point y in pixels; default ``(height - 1) / 2``.
    :param latency_s: observation latency of the stream, 0.082 s (paper, QR calibration);
        applied by the caller that delivers frames, not by the renderer.
    :param near_m: near clipping plane, metres: geometry closer than this is cut away.
    :param background: BGR colour where no box is drawn.
    :param light_direction: direction towards the light in the world (normalised here).
    :param ambient: share of the light that reaches faces turned away from the light, 0..1.
    :param brightness_jitter: per-frame brightness offset std, grey levels (inferred: auto
        exposure and lighting changes of a few per cent).
    :param contrast_jitter: per-frame contrast gain std, relative (inferred).
    :param noise_std: pixel noise std, grey levels (inferred: typical for a small CMOS
        sensor in indoor light).
    """

    width: int = 320
    height: int = 240
    frame_rate_hz: float = 60.0
    fx: float = 306.2
    fy: float = 305.3
    cx: float | None = None
    cy: float | None = None
    latency_s: float = 0.082
    near_m: float = 0.01
    background: Color = (45, 45, 45)
    light_direction: Vector3 = (0.35, -0.25, 1.0)
    ambient: float = 0.45
    brightness_jitter: float = 4.0
    contrast_jitter: float = 0.03
    noise_std: float = 2.5

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 16:
                raise ConfigError(f"CameraParams.{name} must be an integer >= 16 px, got {v!r}")
        for name in ("frame_rate_hz", "fx", "fy", "near_m"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigError(f"CameraParams.{name} must be finite and > 0, got {v}")
            object.__setattr__(self, name, v)
        for name in ("latency_s", "brightness_jitter", "contrast_jitter", "noise_std"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"CameraParams.{name} must be finite and >= 0, got {v}")
            object.__setattr__(self, name, v)
        ambient = float(self.ambient)
        if not 0.0 <= ambient <= 1.0:
            raise ConfigError(f"CameraParams.ambient must be in [0, 1], got {ambient}")
        object.__setattr__(self, "ambient", ambient)
        if self.cx is None:
            object.__setattr__(self, "cx", (self.width - 1) / 2.0)
        if self.cy is None:
            object.__setattr__(self, "cy", (self.height - 1) / 2.0)
        for name in ("cx", "cy"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise ConfigError(f"CameraParams.{name} must be finite, got {v}")
            object.__setattr__(self, name, v)
        light = _vector3("CameraParams", "light_direction", self.light_direction)
        norm = math.sqrt(sum(v * v for v in light))
        if norm == 0.0:
            raise ConfigError("CameraParams.light_direction must not be zero")
        object.__setattr__(self, "light_direction", tuple(v / norm for v in light))
        object.__setattr__(self, "background", _color("CameraParams", self.background))

    def principal_point(self) -> tuple[float, float]:
        """``(cx, cy)`` in pixels."""
        cx = (self.width - 1) / 2.0 if self.cx is None else self.cx
        cy = (self.height - 1) / 2.0 if self.cy is None else self.cy
        return cx, cy

    def camera_matrix(self) -> FloatArray:
        """The 3x3 intrinsic matrix ``K``."""
        cx, cy = self.principal_point()
        return np.array([[self.fx, 0.0, cx], [0.0, self.fy, cy], [0.0, 0.0, 1.0]])

    def horizontal_fov_deg(self) -> float:
        """Horizontal field of view in degrees (at the image centre)."""
        return math.degrees(2.0 * math.atan(self.width / 2.0 / self.fx))


class _BoxArrays:
    """Boxes as stacked arrays for vectorised transforms."""

    __slots__ = (
        "axes",
        "center",
        "colors",
        "corners",
        "face_centers",
        "half",
        "layer",
        "normals",
        "offsets",
    )

    def __init__(self, boxes: Sequence[Box], light: FloatArray, ambient: float) -> None:
        n = len(boxes)
        rot = np.array([b.rotation_matrix() for b in boxes]).reshape(n, 3, 3)
        self.axes: FloatArray = rot.transpose(0, 2, 1)  # axes[b, a] = box axis a in the world
        self.center = np.array([b.center for b in boxes], dtype=np.float64).reshape(n, 3)
        self.half = np.array([b.size for b in boxes], dtype=np.float64).reshape(n, 3) / 2.0
        self.layer = np.array([b.layer for b in boxes], dtype=np.int64)
        local = _SIGNS[None, :, :] * self.half[:, None, :]
        self.offsets: FloatArray = np.einsum("bij,bkj->bki", rot, local)  # corners - center
        self.corners: FloatArray = self.offsets + self.center[:, None, :]
        self.normals: FloatArray = np.einsum("bij,fj->bfi", rot, _NORMALS)
        self.face_centers: FloatArray = self.corners[:, _FACES, :].mean(axis=2)
        shade = ambient + (1.0 - ambient) * np.clip(self.normals @ light, 0.0, None)
        base = np.array([b.color for b in boxes], dtype=np.float64).reshape(n, 1, 3)
        self.colors: list[list[tuple[float, float, float]]] = [
            [tuple(c) for c in box_colors]
            for box_colors in np.minimum(base * shade[:, :, None], 255.0).tolist()
        ]

    def __len__(self) -> int:
        return len(self.layer)

    def merged(self, other: _BoxArrays) -> _BoxArrays:
        """These boxes followed by *other*'s."""
        out = object.__new__(_BoxArrays)
        for name in _ARRAY_FIELDS:
            setattr(out, name, np.concatenate((getattr(self, name), getattr(other, name))))
        out.colors = self.colors + other.colors
        return out

    def moved(self, centers: FloatArray, static: _BoxArrays, template: _BoxArrays) -> _BoxArrays:
        """*static* followed by these boxes moved to *centers* ``(n, 3)`` (same rotations).

        *template* is ``static.merged(self)`` (or ``self`` when *static* is empty): its
        pose-free arrays are shared. Each array equals that of building the moved boxes
        afresh and merging them after *static*: the corners are the same sums of the same
        rotated offsets and centres.
        """
        corners = self.offsets + centers[:, None, :]
        # .mean(axis=2) as NumPy computes it: the sum, then a division by the count
        face_centers = np.add.reduce(corners[:, _FACES, :], axis=2) / 4
        out = object.__new__(_BoxArrays)
        out.axes, out.half, out.layer = template.axes, template.half, template.layer
        out.normals, out.offsets, out.colors = template.normals, template.offsets, template.colors
        if len(static):
            out.center = np.concatenate((static.center, centers))
            out.corners = np.concatenate((static.corners, corners))
            out.face_centers = np.concatenate((static.face_centers, face_centers))
        else:
            out.center, out.corners, out.face_centers = centers, corners, face_centers
        return out


_ARRAY_FIELDS: Final = (
    "axes",
    "center",
    "half",
    "layer",
    "offsets",
    "corners",
    "normals",
    "face_centers",
)

_SEPARATION_EPS: Final[float] = 1e-7
"""Boxes closer than this (metres) along an axis count as touching, hence separated."""


def _draw_order(boxes: _BoxArrays, eye: FloatArray) -> list[int]:
    """:func:`_draw_order_array` as a list."""
    return list(_draw_order_array(boxes, eye).tolist())


def _draw_order_array(boxes: _BoxArrays, eye: FloatArray) -> IntArray:
    """Painter's order: by layer, then every box that could hide another after it.

    If a plane separates two convex boxes, the one on the camera's side can hide the
    other but not the reverse, so it is drawn later. Candidate planes are the boxes' face
    planes (enough for adjacent and for stacked boxes). Pairs without such a plane, and
    cycles, fall back to the distance of each box's closest point (far first).
    """
    n = len(boxes)
    local = (boxes.axes @ (eye - boxes.center)[:, :, None])[:, :, 0]
    outside = np.maximum(np.abs(local) - boxes.half, 0.0)
    # np.linalg.norm(outside, axis=1), spelt out as it computes it (without its overhead)
    distance = np.sqrt(np.add.reduce(outside * outside, axis=1))
    if n == 1:
        return np.zeros(1, np.int64)
    proj = (boxes.axes.reshape(3 * n, 3) @ boxes.corners.reshape(8 * n, 3).T).reshape(n, 3, n, 8)
    cam = boxes.axes @ eye  # [owner, axis]
    return _kernel.draw_order(distance, boxes.layer, proj, cam, _SEPARATION_EPS)


class CameraRenderer:
    """Renders a fixed scene, plus boxes that move, from camera poses.

    :param params: intrinsics and effects.
    :param scene: the boxes that do not move (e.g. :func:`lap_joint_scene`).
    :param rng: the only source of randomness (lighting jitter and pixel noise).
    """

    __slots__ = (
        "_background",
        "_center",
        "_guard",
        "_light",
        "_moving",
        "_noise",
        "_params",
        "_polygons",
        "_rng",
        "_solids",
        "_static",
        "_static_boxes",
    )

    def __init__(
        self, params: CameraParams, scene: Sequence[Box], rng: np.random.Generator
    ) -> None:
        self._params = params
        self._rng = rng
        self._light = np.array(params.light_direction)
        self._static_boxes = tuple(scene)
        self._static = _BoxArrays(self._static_boxes, self._light, params.ambient)
        self._background: UInt8Array = np.empty((params.height, params.width, 3), np.uint8)
        self._background[:] = params.background
        w, h = params.width, params.height
        # Polygons are cut to this band around the image: OpenCV slows down on huge
        # coordinates, and the cut cannot change pixels inside the image.
        self._guard: tuple[Point2, Point2] = ((-w, -h), (2.0 * w, 2.0 * h))
        self._noise: tuple[UInt8Array, UInt8Array] | None = None
        self._center = params.principal_point()
        # The dynamic boxes of the last frame, less their positions: (their size, rotation,
        # colour and layer; their arrays; those merged after the static ones). A held stud
        # only moves, so its rotated corners, normals and shades are computed once.
        self._moving: tuple[tuple[object, ...], _BoxArrays, _BoxArrays] | None = None
        # the kernel's output buffers (vertices, vertex counts, faces), grown on demand
        self._polygons: tuple[npt.NDArray[np.int32], IntArray, IntArray] | None = None
        self._solids: dict[tuple[int, ...], UInt8Array] = {}

    @property
    def params(self) -> CameraParams:
        """The camera parameters."""
        return self._params

    def render(
        self, T_wc: PoseLike, dynamic: Sequence[Box] = (), *, effects: bool = True
    ) -> UInt8Array:
        """Render the scene and *dynamic* boxes from camera pose *T_wc*.

        :param T_wc: pose of the camera in the world (OpenCV camera axes).
        :param dynamic: boxes for this frame only (e.g. :func:`held_stud_box`).
        :param effects: apply lighting jitter and pixel noise (draws from the generator).
        :returns: a new BGR image ``(height, width, 3)``, ``uint8``.
        """
        T = as_se3(T_wc, "camera pose T_wc")
        image = self._background.copy()
        boxes = self._scene_boxes(dynamic) if dynamic else self._static
        self._draw(image, T, boxes)
        if effects:
            image = self.apply_effects(image)
        return image

    def _scene_boxes(self, dynamic: Sequence[Box]) -> _BoxArrays:
        """The static boxes followed by *dynamic*."""
        key = tuple((b.size, b.rotation, b.color, b.layer) for b in dynamic)
        if self._moving is None or self._moving[0] != key:
            moving = _BoxArrays(tuple(dynamic), self._light, self._params.ambient)
            template = self._static.merged(moving) if len(self._static) else moving
            self._moving = (key, moving, template)
            return template
        _, moving, template = self._moving
        n = len(dynamic)
        centers = np.array([b.center for b in dynamic], dtype=np.float64).reshape(n, 3)
        return moving.moved(centers, self._static, template)

    def project(self, T_wc: PoseLike, points_world: npt.ArrayLike) -> FloatArray:
        """Pixel coordinates ``(N, 2)`` of world points (NaN for points behind the near plane).

        :param T_wc: camera pose in the world.
        :param points_world: ``(N, 3)`` points in metres.
        """
        T = as_se3(T_wc, "camera pose T_wc")
        pts = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        cam = (pts - T[:3, 3]) @ T[:3, :3]
        p = self._params
        cx, cy = p.principal_point()
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack(
                (p.fx * cam[:, 0] / cam[:, 2] + cx, p.fy * cam[:, 1] / cam[:, 2] + cy), axis=1
            )
        uv[cam[:, 2] < p.near_m] = np.nan
        return np.asarray(uv, dtype=np.float64)

    def apply_effects(self, image: UInt8Array) -> UInt8Array:
        """Per-frame lighting jitter (contrast about mid-grey, brightness) and pixel noise.

        The noise is a random window of a Gaussian field drawn once from the generator
        (64 px larger than the image each way): drawing 230k fresh normals per frame would
        cost more than the whole render.

        :param image: BGR ``uint8`` of this camera's size.
        :returns: a new image.
        """
        p = self._params
        if image.shape != (p.height, p.width, 3) or image.dtype != np.uint8:
            raise DataError(
                f"image must be uint8 of shape {(p.height, p.width, 3)}, "
                f"got {image.dtype} {image.shape}"
            )
        jitter = self._rng.standard_normal(2)
        gain = 1.0 + p.contrast_jitter * float(jitter[0])
        offset = 128.0 * (1.0 - gain) + p.brightness_jitter * float(jitter[1])
        out = cv2.addWeighted(image, gain, image, 0.0, offset)
        if p.noise_std > 0.0:
            positive, negative = self._noise_field()
            oy, ox = (int(v) for v in self._rng.integers(0, _NOISE_PAD, size=2))
            window = np.s_[oy : oy + p.height, ox : ox + p.width]
            out = cv2.subtract(cv2.add(out, positive[window]), negative[window])
        return np.asarray(out, dtype=np.uint8)

    def _noise_field(self) -> tuple[UInt8Array, UInt8Array]:
        if self._noise is None:
            p = self._params
            shape = (p.height + _NOISE_PAD, p.width + _NOISE_PAD, 3)
            field = self._rng.standard_normal(shape, dtype=np.float32)
            np.multiply(field, p.noise_std, out=field)
            np.rint(field, out=field)
            # the positive and the negative part, each at most 255
            part = np.clip(field, 0.0, 255.0)
            positive = part.astype(np.uint8)
            np.clip(np.negative(field, out=field), 0.0, 255.0, out=part)
            self._noise = (positive, part.astype(np.uint8))
        return self._noise

    def _solid(self, color: tuple[float, float, float]) -> UInt8Array:
        """An image of one colour: what OpenCV paints for the float *color* (``saturate_cast``
        of each channel: round half to even, clamp to 0..255). Kept per colour: broadcasting
        a pixel into an image costs about a millisecond in numpy, copying one 10 us."""
        key = tuple(min(max(int(np.rint(c)), 0), 255) for c in color)
        solid = self._solids.get(key)
        if solid is None:
            p = self._params
            solid = np.empty((p.height, p.width, 3), np.uint8)
            solid[:] = key
            if len(self._solids) >= 16:
                self._solids.clear()
            self._solids[key] = solid
        return solid

    def _draw(self, image: UInt8Array, T: FloatArray, boxes: _BoxArrays) -> None:
        if len(boxes) == 0:
            return
        p = self._params
        R, eye = T[:3, :3], T[:3, 3]
        # Front faces: the camera is on the outer side of the face's plane.
        visible = np.einsum("bfi,bfi->bf", boxes.normals, boxes.face_centers - eye) < 0.0
        order = _draw_order_array(boxes, eye)
        cam = (boxes.corners - eye) @ R  # (B, 8, 3) in the camera frame
        n = 6 * len(boxes)
        if self._polygons is None or len(self._polygons[1]) < n:
            self._polygons = (
                np.empty((n, _kernel.MAX_VERTICES, 2), np.int32),
                np.empty(n, np.int64),
                np.empty(n, np.int64),
            )
        pts, counts, faces = self._polygons
        (lo_u, lo_v), (hi_u, hi_v) = self._guard
        cx, cy = self._center
        drawn = _kernel.face_polygons(
            cam, visible, order, p.near_m, p.fx, p.fy, cx, cy,
            float(lo_u), float(lo_v), float(hi_u), float(hi_v), p.width, p.height,
            pts, counts, faces,
        )  # fmt: skip
        colors = boxes.colors
        fill = cv2.fillConvexPoly
        for i, (m, face) in enumerate(
            zip(counts[:drawn].tolist(), faces[:drawn].tolist(), strict=True)
        ):
            b, f = divmod(face, 6)
            if m < 0:
                # a face that covers the image (the floor, seen from above): what filling
                # it paints, every pixel its colour rounded as OpenCV rounds a Scalar
                np.copyto(image, self._solid(colors[b][f]))
                continue
            fill(image, pts[i, :m], colors[b][f], cv2.LINE_AA, _SHIFT)


def compile_kernels() -> None:
    """Compile (or load from numba's on-disk cache) the renderer's kernels now by drawing
    the lap joint with a held stud from above, near enough to cut the near plane: a parent
    calls it before forking workers, which then inherit them."""
    r = CameraRenderer(CameraParams(), lap_joint_scene(), np.random.default_rng(0))
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T_stud = np.eye(4)
    for height in (0.3, 0.005):
        T[:3, 3] = (-0.1, 0.0, height)
        T_stud[:3, 3] = (-0.1, 0.0, height - 0.2)
        r.render(T, (held_stud_box(T_stud),), effects=False)


def lap_joint_scene(
    *,
    stud_width_m: float = 0.095,
    stud_height_m: float = 0.045,
    stud_length_m: float = 0.8,
    slot_width_m: float = 0.047,
    slot_length_m: float = 0.15,
    slot_depth_m: float = 0.0225,
    end_top_center: Vector3 = (0.0, 0.0, 0.0),
    yaw_rad: float = 0.0,
    floor_z_m: float = -0.9,
    timber_color: Color = (120, 175, 215),
    floor_color: Color = (95, 100, 105),
) -> tuple[Box, ...]:
    """The fixed horizontal stud with a slot at its free end, and the floor below.

    Stud frame (before *yaw_rad* about the vertical through *end_top_center*): the stud runs
    along -x from its free end at x = 0; y across its width, centred; z up, top face at 0.
    The slot is cut into the top at the free end: open at the end and at the top,
    *slot_length_m* long, *slot_depth_m* deep, *slot_width_m* wide (centred). The held
    stud lands on the slot floor and slides along -x to the slot's end wall. A slot at
    least as wide as the stud is a lap cut across the whole width (no side walls).

    Defaults (inferred; the paper shows the joint only in a figure): a 45 x 95 mm timber
    stud lying flat (95 mm across, 45 mm high), a slot that takes the held stud's 45 mm
    side with 1 mm clearance per side, half the stud's height deep (a lap joint halves
    the members), 150 mm long (the held stud's 95 mm side plus 55 mm of sliding).
    Colours: light pine; grey floor.

    :returns: the boxes; the floor has layer -1.
    """
    names = (
        ("stud_width_m", stud_width_m),
        ("stud_height_m", stud_height_m),
        ("stud_length_m", stud_length_m),
        ("slot_width_m", slot_width_m),
        ("slot_length_m", slot_length_m),
        ("slot_depth_m", slot_depth_m),
    )
    for name, value in names:
        if not (math.isfinite(value) and value > 0.0):
            raise ConfigError(f"lap_joint_scene {name} must be finite and > 0, got {value}")
    if slot_length_m >= stud_length_m:
        raise ConfigError(
            f"lap_joint_scene slot_length_m ({slot_length_m}) must be shorter than "
            f"stud_length_m ({stud_length_m})"
        )
    if slot_depth_m >= stud_height_m:
        raise ConfigError(
            f"lap_joint_scene slot_depth_m ({slot_depth_m}) must be less than "
            f"stud_height_m ({stud_height_m})"
        )
    origin = np.array(_vector3("lap_joint_scene", "end_top_center", end_top_center))
    if floor_z_m >= origin[2] - stud_height_m:
        raise ConfigError(
            f"lap_joint_scene floor_z_m ({floor_z_m}) must be below the stud's bottom "
            f"({origin[2] - stud_height_m})"
        )
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    rotation = None if yaw_rad == 0.0 else R

    def box(lo: Sequence[float], hi: Sequence[float], color: Color) -> Box:
        lo_a, hi_a = np.array(lo), np.array(hi)
        center = origin + R @ ((lo_a + hi_a) / 2.0)
        return Box(tuple(center.tolist()), tuple((hi_a - lo_a).tolist()), rotation, color)

    W, H, L = stud_width_m, stud_height_m, stud_length_m
    boxes = [
        box((-L, -W / 2, -H), (-slot_length_m, W / 2, 0.0), timber_color),
        box((-slot_length_m, -W / 2, -H), (0.0, W / 2, -slot_depth_m), timber_color),
    ]
    if slot_width_m < W:
        for sign in (-1.0, 1.0):
            inner, outer = sign * slot_width_m / 2, sign * W / 2
            boxes.append(
                box(
                    (-slot_length_m, min(inner, outer), -slot_depth_m),
                    (0.0, max(inner, outer), 0.0),
                    timber_color,
                )
            )
    floor = Box(
        (float(origin[0]), float(origin[1]), floor_z_m - 0.005),
        (8.0, 8.0, 0.01),
        None,
        floor_color,
        -1,
    )
    return (floor, *boxes)


def held_stud_box(
    T_w_stud: PoseLike,
    *,
    width_m: float = 0.045,
    depth_m: float = 0.095,
    length_m: float = 0.4,
    color: Color = (110, 165, 205),
) -> Box:
    """The vertical stud held by the gripper, as a box at its current pose.

    :param T_w_stud: pose of the stud's bottom-face centre in the world; the stud extends
        along its +z for *length_m*, with *width_m* along x and *depth_m* along y
        (45 x 95 mm timber, paper).
    :param length_m: visible length from the bottom face up to the gripper (inferred).
    """
    T = as_se3(T_w_stud, "held stud pose")
    if not (math.isfinite(length_m) and length_m > 0.0):
        raise ConfigError(f"held_stud_box length_m must be finite and > 0, got {length_m}")
    center = T[:3, 3] + T[:3, :3] @ np.array([0.0, 0.0, length_m / 2.0])
    # The stud keeps its size, rotation and colour from frame to frame: validated once
    # (a Box at the origin), then only moved (the centre is finite: as_se3 checked T).
    key = (T[:3, :3].tobytes(), width_m, depth_m, length_m, tuple(color))
    template = _HELD_STUDS.get(key)
    if template is None:
        template = Box((0.0, 0.0, 0.0), (width_m, depth_m, length_m), T[:3, :3], color)
        if len(_HELD_STUDS) >= _HELD_STUDS_KEPT:
            _HELD_STUDS.clear()
        _HELD_STUDS[key] = template
    box = object.__new__(Box)
    object.__setattr__(box, "center", tuple(center.tolist()))
    for name in ("size", "rotation", "color", "layer"):
        object.__setattr__(box, name, getattr(template, name))
    return box


_HELD_STUDS: dict[tuple[object, ...], Box] = {}
"""Validated held-stud boxes at the origin, by rotation bytes, size and colour."""
_HELD_STUDS_KEPT: Final[int] = 64
"""At most this many are kept (a stud that rotates would otherwise fill the dict)."""


@dataclass(frozen=True, slots=True)
class QRMonitor:
    """A flat screen that shows a QR code, for the camera-latency calibration.

    :param center: centre of the screen in the world, metres.
    :param rotation: screen-to-world rotation whose columns are the screen's right, down
        and into-the-screen directions; the screen is seen from the side of its -z.
    :param width_m: side of the square area the code is drawn in (quiet zone included).
    """

    center: Vector3
    rotation: RotationLike
    width_m: float = 0.2

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vector3("QRMonitor", "center", self.center))
        rotation = _rotation("QRMonitor", self.rotation)
        if rotation is None:
            raise ConfigError("QRMonitor.rotation must be a 3x3 rotation matrix, got None")
        object.__setattr__(self, "rotation", rotation)
        if not (math.isfinite(self.width_m) and self.width_m > 0.0):
            raise ConfigError(f"QRMonitor.width_m must be finite and > 0, got {self.width_m}")

    def rotation_matrix(self) -> FloatArray:
        """The screen-to-world rotation as a new 3x3 array."""
        return np.array(self.rotation, dtype=np.float64).reshape(3, 3)

    @classmethod
    def in_front_of(cls, T_wc: PoseLike, distance_m: float, width_m: float = 0.2) -> QRMonitor:
        """A screen facing the camera, centred on its optical axis at *distance_m*."""
        T = as_se3(T_wc, "camera pose T_wc")
        center = T[:3, 3] + distance_m * T[:3, 2]
        return cls(tuple(center.tolist()), T[:3, :3], width_m)

    def corners(self) -> FloatArray:
        """Screen corners in the world, shape ``(4, 3)``: top-left, top-right,
        bottom-right, bottom-left as a viewer of the screen sees them."""
        R = self.rotation_matrix()
        h = self.width_m / 2.0
        local = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])
        return np.asarray(local @ R.T + np.array(self.center))


def qr_time_text(t_display: float) -> str:
    """The text a calibration monitor encodes for clock time *t_display* (microseconds)."""
    if not math.isfinite(t_display):
        raise DataError(f"QR time must be finite, got {t_display}")
    return f"{t_display:.6f}"


def parse_qr_time(text: str) -> float:
    """Inverse of :func:`qr_time_text`.

    :raises DataError: if *text* is not a decimal time.
    """
    try:
        value = float(text)
    except ValueError as exc:
        raise DataError(
            f"QR text must be a time in seconds like '12.345678', got {text!r}"
        ) from exc
    if not math.isfinite(value):
        raise DataError(f"QR text must be a finite time, got {text!r}")
    return value


def qr_code_image(text: str, *, pixels_per_module: int = 8, quiet_modules: int = 4) -> UInt8Array:
    """A black-on-white QR code of *text* (OpenCV's encoder) with a quiet zone, BGR."""
    code = cv2.QRCodeEncoder.create().encode(text)
    if code is None or code.size == 0:
        raise DataError(f"OpenCV could not encode {text!r} as a QR code")
    code = cv2.copyMakeBorder(
        code,
        quiet_modules,
        quiet_modules,
        quiet_modules,
        quiet_modules,
        cv2.BORDER_CONSTANT,
        value=255,
    )
    side = code.shape[0] * pixels_per_module
    big = cv2.resize(code, (side, side), interpolation=cv2.INTER_NEAREST)
    return np.asarray(cv2.cvtColor(big, cv2.COLOR_GRAY2BGR), dtype=np.uint8)


def render_qr_monitor(
    renderer: CameraRenderer,
    T_wc: PoseLike,
    monitor: QRMonitor,
    t_display: float,
    *,
    dynamic: Sequence[Box] = (),
    effects: bool = True,
) -> UInt8Array:
    """A camera image of *monitor* showing the QR code of :func:`qr_time_text(t_display)`.

    The scene is rendered first, then the code is mapped onto the screen by the homography
    of its projected corners (nothing is drawn if the screen faces away or reaches behind
    the near plane), then the effects are applied.

    :param renderer: the camera (its scene is drawn behind the screen).
    :param t_display: the clock time the monitor shows, seconds.
    """
    T = as_se3(T_wc, "camera pose T_wc")
    image = renderer.render(T, dynamic, effects=False)
    corners = monitor.corners()
    normal_in = monitor.rotation_matrix()[:, 2]
    facing = float(normal_in @ (np.array(monitor.center) - T[:3, 3])) > 0.0
    uv = renderer.project(T, corners)
    if facing and np.all(np.isfinite(uv)):
        code = qr_code_image(qr_time_text(t_display))
        side = float(code.shape[0] - 1)
        src = np.array([[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]], dtype=np.float32)
        H = cv2.getPerspectiveTransform(src, uv.astype(np.float32))
        p = renderer.params
        cv2.warpPerspective(
            code,
            H,
            (p.width, p.height),
            dst=image,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_TRANSPARENT,
        )
    if effects:
        image = renderer.apply_effects(image)
    return image
