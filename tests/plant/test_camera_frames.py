"""The camera's frames, byte for byte: a guard for every change to the render path.

``camera_shots.npz`` holds 96 camera shots (capture time, camera pose, held stud tip),
evenly spaced over the smoke scenario's demonstration 0 (approach, descent into the slot,
slide). They are rendered by the smoke scenario's plant from a seeded camera generator, and
the SHA-256 digests of the frames (with and without the effects), of their 96 x 96 HOG
inputs and of their 600-D HOG vectors must be the ones the renderer and encoder before the
compiled render path produced (commit 75858b5). A speed-up that moves one pixel by one grey
level, or one HOG number by one bit, fails here.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from latsim.plant.camera import held_stud_box
from latsim.plant.plant import CameraShot, Plant
from latsim.sensing import encode_image_hog, hog_input
from latsim.sim.cell import plant_params
from latsim.sim.scenario import load

SHOTS = Path(__file__).with_name("camera_shots.npz")
SMOKE = Path(__file__).resolve().parents[2] / "scenarios" / "smoke.toml"

# the digests of the code before the compiled render path (75858b5)
FRAMES = "2220a34af20ed58d7c8195e4e2f6d13bafe1352b997c226e6c5c557f8d22ded5"
PLAIN = "7507c19b45b6fd5d3cb142313e190a4206bf9a1a20629cc40fde30ae15b0eb9d"
HOG_INPUTS = "0efa03fce7c207d6cf6da80b9b333a4f4f99a574fb4bbea5a0029581fa3bfd46"
HOG_VECTORS = "28577ba4747c146f6ab3671d956a520fe04a7caadb396e9a16e6c44dbd1d9826"


def _shots() -> list[CameraShot]:
    data = np.load(SHOTS)
    return [
        CameraShot(float(t), np.array(T), np.array(s))
        for t, T, s in zip(data["t_s"], data["T_wc"], data["stud_position"], strict=True)
    ]


def _plant(seed: int = 7) -> Plant:
    return Plant(
        plant_params(load(SMOKE)),
        ft_rng=np.random.default_rng(0),
        camera_rng=np.random.default_rng(seed),
    )


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    plant = _plant()
    return [plant.render(shot) for shot in _shots()]


def _digest(arrays: list[np.ndarray]) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def test_the_frames_are_the_reference_frames(frames: list[np.ndarray]) -> None:
    assert all(f.shape == (240, 320, 3) and f.dtype == np.uint8 for f in frames)
    assert _digest(frames) == FRAMES


def test_the_frames_without_effects_are_the_reference_frames() -> None:
    plant = _plant()
    renderer = plant.renderer
    images = []
    for shot in _shots():
        # Plant.render's boxes, without the lighting jitter and pixel noise
        T_stud = np.eye(4)
        T_stud[:3, 3] = shot.stud_position
        images.append(renderer.render(shot.T_wc, (held_stud_box(T_stud),), effects=False))
    assert _digest(images) == PLAIN


def test_the_hog_inputs_and_vectors_are_the_reference_ones(frames: list[np.ndarray]) -> None:
    assert _digest([hog_input(f) for f in frames]) == HOG_INPUTS
    assert _digest([encode_image_hog(f) for f in frames]) == HOG_VECTORS
