"""Dataset provenance: demos of other parameters are never mixed in, missing ones are named."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from latsim.data import (
    POSE7_COLUMNS,
    WRENCH_COLUMNS,
    Episode,
    FrameStream,
    VectorStream,
    check_dataset,
    create_dataset,
    list_episodes,
    write_episode,
)
from latsim.data.dataset import DATASET_FILE
from latsim.errors import DataError

KEY_A = "a" * 64
KEY_B = "b" * 64
PARAMS_A = {"camera": {"width": 320, "height": 240}, "demos": {"demos": 3, "demo_seed": 0}}
PARAMS_B = {"camera": {"width": 160, "height": 240}, "demos": {"demos": 3, "demo_seed": 0}}


def make_episode(seed: int, extra: dict[str, Any] | None = None) -> Episode:
    t = 0.05 * np.arange(10)
    pose = np.zeros((10, 7))
    pose[:, 0] = seed + t
    pose[:, 3] = 1.0
    images = [np.full((8, 8), 10 * k, dtype=np.uint8) for k in range(3)]
    return Episode(
        vectors={
            "pose": VectorStream(t, t + 0.004, pose, POSE7_COLUMNS),
            "wrench": VectorStream(t, t + 0.002, np.zeros((10, 6)), WRENCH_COLUMNS),
        },
        frames={"frames": FrameStream.from_images(t[:3], t[:3] + 0.08, images)},
        seed=seed,
        success=True,
        extra=extra or {},
    )


def provenance(key: str, params: dict[str, Any], expected: int = 3) -> dict[str, Any]:
    return {
        "demo_parameters_key": key,
        "demos_key": key[:16],
        "code_version": "0.1.0+src.000000000000",
        "expected_episodes": expected,
        "demo_parameters": params,
    }


def write_demo(directory: Path, index: int, key: str | None) -> Path:
    extra: dict[str, Any] = {"scenario_sha256": "c" * 64}
    if key is not None:
        extra.update(demo_parameters_key=key, code_version="0.1.0+src.000000000000")
    return write_episode(directory, make_episode(index, extra), f"demo_{index:06d}", durable=False)


@pytest.fixture(scope="module")
def complete(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("integrity") / "demos"
    create_dataset(directory, "demos", extra=provenance(KEY_A, PARAMS_A))
    for index in range(3):
        write_demo(directory, index, KEY_A)
    return directory


@pytest.fixture
def dataset(complete: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(complete, tmp_path / "demos"))


def test_a_complete_dataset_of_one_key_passes(dataset: Path) -> None:
    check = check_dataset(dataset)
    assert check.ok
    assert check.notes == ()
    assert check.episode_names == ("demo_000000", "demo_000001", "demo_000002")


def test_create_dataset_refuses_demos_of_other_parameters(dataset: Path) -> None:
    before = (dataset / DATASET_FILE).read_bytes()
    with pytest.raises(DataError) as caught:
        create_dataset(dataset, "demos", extra=provenance(KEY_B, PARAMS_B), exist_ok=True)
    message = str(caught.value)
    assert str(dataset / DATASET_FILE) in message
    assert KEY_A[:16] in message
    assert KEY_B[:16] in message
    assert "camera.width: 320 -> 160" in message
    assert "camera.height" not in message
    assert "--out" in message
    assert (dataset / DATASET_FILE).read_bytes() == before
    # the same parameters reopen it (a resumed recording), as does a caller with no key
    create_dataset(dataset, "demos", extra=provenance(KEY_A, PARAMS_A), exist_ok=True)
    create_dataset(dataset, "demos", exist_ok=True)


def test_create_dataset_refuses_to_add_keyed_demos_to_a_dataset_without_a_key(
    tmp_path: Path,
) -> None:
    old = tmp_path / "old"
    create_dataset(old, "old", extra={"scenario_sha256": "c" * 64})
    with pytest.raises(DataError, match="records no demo_parameters_key"):
        create_dataset(old, "old", extra=provenance(KEY_A, PARAMS_A), exist_ok=True)


def test_an_episode_of_another_key_or_without_one_is_a_problem(dataset: Path) -> None:
    file = dataset / "episodes" / "demo_000001" / "episode.json"
    meta = json.loads(file.read_text())
    meta["extra"]["demo_parameters_key"] = KEY_B
    file.write_text(json.dumps(meta))
    (problem,) = check_dataset(dataset).problems
    assert KEY_B[:16] in problem
    assert KEY_A[:16] in problem
    assert "demo_000001" in problem
    del meta["extra"]["demo_parameters_key"]
    file.write_text(json.dumps(meta))
    (problem,) = check_dataset(dataset).problems
    assert "record no demo_parameters_key" in problem
    assert "demo_000001" in problem


def test_a_missing_or_unexpected_episode_is_named(dataset: Path) -> None:
    shutil.rmtree(dataset / "episodes" / "demo_000001")
    (problem,) = check_dataset(dataset).problems
    assert "expects 3 episodes" in problem
    assert "found 2" in problem
    assert "missing demo_000001" in problem
    write_demo(dataset, 1, KEY_A)
    write_demo(dataset, 3, KEY_A)
    (problem,) = check_dataset(dataset).problems
    assert "found 4" in problem
    assert "not expected demo_000003" in problem


def test_a_dataset_without_provenance_passes_unless_simulated_by_older_code(
    tmp_path: Path,
) -> None:
    plain = tmp_path / "plain"
    create_dataset(plain, "plain")
    write_episode(plain, make_episode(0), durable=False)
    assert check_dataset(plain).ok
    legacy = tmp_path / "legacy"
    create_dataset(legacy, "legacy", extra={"scenario_sha256": "c" * 64})
    write_demo(legacy, 0, None)
    (problem,) = check_dataset(legacy).problems
    assert "kept no provenance" in problem
    write_demo(legacy, 1, KEY_A)
    assert "several" in check_dataset(legacy).problems[0]
    assert len(list_episodes(legacy)) == 2
