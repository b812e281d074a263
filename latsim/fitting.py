"""Fit a policy on a demonstration dataset: process the demos, fit the k-NN, save it.

This is the glue above :mod:`latsim.data` and :mod:`latsim.policy` used by ``latsim fit``
and by the sweep's cached policy step.

Before any demo is processed, the dataset's provenance is checked
(:func:`latsim.data.check_dataset`): every episode must come from the demo parameters the
dataset records and the dataset must hold as many episodes as it expects. A mismatch stops
the fit unless it is explicitly allowed. The policy's metadata then records the dataset's
provenance, so ``latsim rollout`` can tell which scenarios it was fitted for.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from latsim.data import (
    DatasetCheck,
    DemoProcessing,
    ProcessedDemos,
    check_dataset,
    process_dataset,
)
from latsim.errors import ConfigError, DataError
from latsim.policy import KNNPolicy
from latsim.provenance import KEY_LENGTH, code_version


@dataclass(frozen=True, slots=True)
class FitSummary:
    """What ``latsim fit`` did: where the policy went and what it was fitted on.

    :param warnings: mismatches that *allow_mismatch* let through, and other notes, one
        line each (empty when the dataset is exactly what it says it is).
    """

    policy_dir: Path
    dataset: str
    episodes: int
    samples: int
    grid_rows: int
    observation_dim: int
    horizon: int
    k: int
    warnings: tuple[str, ...] = ()


def demos_digest(observations: np.ndarray, actions: np.ndarray) -> str:
    """SHA-256 of the training arrays, so a policy names exactly the data it came from."""
    digest = hashlib.sha256()
    for array in (observations, actions):
        digest.update(str(array.shape).encode())
        digest.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    return digest.hexdigest()


def check_fit_inputs(
    demos_dir: Path | str, policy_dir: Path | str, *, k: int, overwrite: bool
) -> DatasetCheck:
    """The checks of :func:`fit_knn_policy` that need no demo processing.

    :raises ConfigError: bad *k*, or *policy_dir* exists and not *overwrite*.
    :raises DataError: the dataset is missing or malformed.
    """
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
        raise ConfigError(f"k must be an integer >= 1, got {k!r}")
    target = Path(policy_dir)
    if target.exists() and not target.is_dir():
        raise ConfigError(f"{target} exists and is not a directory; expected a directory path")
    if target.exists() and not overwrite:
        raise ConfigError(f"{target} already exists; pass overwrite=True to replace it")
    return check_dataset(demos_dir)


def mismatch_message(demos_dir: Path | str, check: DatasetCheck) -> str:
    """One line naming the dataset, its recorded key and every problem of *check*."""
    info = check.info
    key = info.parameters_key
    recorded = (
        f"demo_parameters_key {key[:KEY_LENGTH]}" if key is not None else "no demo_parameters_key"
    )
    return (
        f"{demos_dir}: dataset {info.name!r} ({recorded}) fails its provenance check: "
        f"{'; '.join(check.problems)}"
    )


def fit_knn_policy(
    demos_dir: Path | str,
    policy_dir: Path | str,
    *,
    k: int = 5,
    processing: DemoProcessing | None = None,
    overwrite: bool = False,
    allow_mismatch: bool = False,
    processed: Mapping[str, ProcessedDemos] | None = None,
) -> FitSummary:
    """Process every complete episode of *demos_dir*, fit a :class:`KNNPolicy`, save it.

    The cheap checks run first: *k*, *policy_dir*, and the dataset's provenance (see the
    module docstring).

    :param allow_mismatch: fit even if the episodes do not match the dataset's provenance;
        the problems are returned as warnings and recorded in the policy's metadata.
    :param processed: episodes already processed with *processing*, by directory name
        (:func:`latsim.data.process_dataset`); the others are read and processed.
    :raises DataError: the dataset is missing, empty or malformed (the message names the
        file), or its episodes do not match its provenance and not *allow_mismatch* (the
        message names the dataset, the keys or counts, and ``--allow-mismatch``).
    :raises ConfigError: bad hyper-parameters, or *policy_dir* exists and not *overwrite*.
    """
    config = processing if processing is not None else DemoProcessing()
    check = check_fit_inputs(demos_dir, policy_dir, k=k, overwrite=overwrite)
    if check.problems and not allow_mismatch:
        raise DataError(
            f"{mismatch_message(demos_dir, check)}; pass --allow-mismatch to fit anyway"
        )
    warnings = [*check.notes]
    if check.problems:
        warnings.insert(0, f"{mismatch_message(demos_dir, check)}; fitting anyway")
    info = check.info
    demos = process_dataset(demos_dir, config, episodes=check.episode_paths, processed=processed)
    extra = info.extra
    metadata = {
        "dataset": info.name,
        "dataset_dir": str(Path(demos_dir).resolve()),
        "source_scenario": info.source_scenario,
        "demo_parameters_key": info.parameters_key,
        "demos_key": extra.get("demos_key"),
        "demo_parameters": extra.get("demo_parameters"),
        "dataset_code_version": extra.get("code_version"),
        "expected_episodes": info.expected_episodes,
        "code_version": code_version(),
        "provenance_problems": list(check.problems),
        "episodes": list(demos.episode_names),
        "episode_count": len(demos.episode_names),
        "grid_rows": int(sum(demos.grid_rows)),
        "idle_rows_removed": int(sum(demos.grid_rows) - len(demos)),
        "demos_sha256": demos_digest(demos.observations, demos.actions),
    }
    policy = KNNPolicy.fit(
        demos.observations, demos.actions, demos.layout, metadata, k=k, dt=demos.dt
    )
    policy.save(policy_dir, overwrite=overwrite)
    return FitSummary(
        policy_dir=Path(policy_dir),
        dataset=info.name,
        episodes=len(demos.episode_names),
        samples=len(demos),
        grid_rows=int(sum(demos.grid_rows)),
        observation_dim=int(demos.observations.shape[1]),
        horizon=demos.horizon,
        k=k,
        warnings=tuple(warnings),
    )
