"""`latsim fit`: a dataset on disk becomes a saved k-NN policy that replays its demos."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from latsim.cli import build_parser, main
from latsim.data import (
    POSE7_COLUMNS,
    WRENCH_COLUMNS,
    DemoProcessing,
    Episode,
    FrameStream,
    VectorStream,
    create_dataset,
    process_dataset,
    write_episode,
)
from latsim.policy import KNNPolicy, Observation


def synthetic_episode(speed: float) -> Episode:
    n = 250
    tp = 0.012 * np.arange(n)
    pose = np.zeros((n, 7))
    pose[:, 0] = speed * tp
    pose[:, 2] = 0.8
    pose[:, 3] = 1.0
    tw = np.arange(180) / 60
    wrench = np.outer(np.sin(tw), [0.0, 0.0, -20.0, 0.0, 0.0, 0.0])
    images = []
    for k in range(180):
        image = np.full((60, 80, 3), 40, dtype=np.uint8)
        image[:, 10 + (k % 60) :] = 220
        images.append(image)
    frames = FrameStream.from_images(tw, tw + 0.082, images)
    return Episode(
        vectors={
            "pose": VectorStream(tp, tp + 0.004, pose, POSE7_COLUMNS),
            "wrench": VectorStream(tw, tw + 0.002, wrench, WRENCH_COLUMNS),
        },
        frames={"frames": frames},
        success=True,
    )


@pytest.fixture
def demos_dir(tmp_path: Path) -> Path:
    directory = tmp_path / "demos"
    create_dataset(directory, "synthetic")
    for speed in (0.02, 0.03, 0.04):
        write_episode(directory, synthetic_episode(speed))
    return directory


def test_fit_cli_saves_a_policy_that_replays_a_training_chunk(
    demos_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "policy"
    assert main(["fit", str(demos_dir), "--out", str(out), "-k", "1"]) == 0
    assert "on 3 episodes of 'synthetic'" in capsys.readouterr().out
    policy = KNNPolicy.load(out)
    assert policy.k == 1
    assert policy.metadata["episode_count"] == 3
    demos = process_dataset(demos_dir)
    row = 7
    chunk = policy.predict(
        [Observation(t_obs=1.0, vector=demos.observations[row], anchor=demos.anchors[row])]
    )
    np.testing.assert_allclose(chunk.actions, demos.actions[row], atol=1e-12)
    assert (chunk.t_obs, chunk.horizon, chunk.dim) == (1.0, 16, 9)


def test_fit_cli_reports_a_missing_dataset_and_refuses_to_overwrite(
    demos_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["fit", str(tmp_path / "nowhere"), "--out", str(tmp_path / "p")]) == 2
    assert "nowhere" in capsys.readouterr().err
    out = tmp_path / "policy"
    assert main(["fit", str(demos_dir), "--out", str(out)]) == 0
    assert main(["fit", str(demos_dir), "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["fit", str(demos_dir), "--out", str(out), "--overwrite"]) == 0


# --- issue 10: [policy] horizon and dt_s are what the demos are processed with -------------


def test_fit_cli_takes_the_horizon_and_the_grid_period(demos_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "policy"
    assert main(["fit", str(demos_dir), "--out", str(out), "--horizon", "4", "--dt", "0.2"]) == 0
    policy = KNNPolicy.load(out)
    assert (policy.pred_horizon, policy.dt) == (4, 0.2)
    demos = process_dataset(demos_dir, DemoProcessing(dt=0.2, horizon=4))
    assert policy.n_samples == len(demos)


def test_fit_cli_defaults_are_demo_processing_s(demos_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "policy"
    assert main(["fit", str(demos_dir), "--out", str(out)]) == 0
    policy = KNNPolicy.load(out)
    default = DemoProcessing()
    assert (policy.pred_horizon, policy.dt) == (default.horizon, default.dt) == (16, 0.1)
    helps = {a.dest: a.help for a in _subparser("fit")._actions}
    assert f"default {default.horizon}," in str(helps["horizon"])
    assert f"default {default.dt:g}," in str(helps["dt"])


@pytest.mark.parametrize(
    ("flags", "named"),
    [(["--horizon", "0"], "--horizon"), (["--dt", "0"], "--dt"), (["--dt", "nan"], "--dt")],
)
def test_fit_cli_refuses_a_bad_horizon_or_period(
    demos_dir: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    flags: list[str],
    named: str,
) -> None:
    assert main(["fit", str(demos_dir), "--out", str(tmp_path / "p"), *flags]) == 2
    err = capsys.readouterr().err
    assert named in err
    assert err.count("\n") == 1


def _subparser(name: str) -> argparse.ArgumentParser:
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return commands.choices[name]  # type: ignore[no-any-return]
