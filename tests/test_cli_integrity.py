"""`latsim demos`, `fit` and `rollout` refuse datasets and policies that do not match.

One module-scoped dataset of two smoke demos (and a policy fitted on it) is shared; every
test that changes it works on a copy.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from latsim.cli import main
from latsim.data import list_episodes
from latsim.policy import POLICY_FILE, KNNPolicy
from latsim.provenance import code_version, digest
from latsim.sim.keys import demo_parameters_key, demos_key
from latsim.sim.runs import check_policy_matches
from latsim.sim.scenario import Scenario, load

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("integrity")


@pytest.fixture(scope="module")
def two(workdir: Path) -> Path:
    """The smoke scenario with two demos."""
    file = workdir / "two.toml"
    file.write_text(f'extends = "{SCENARIOS / "smoke.toml"}"\n[experiment]\ndemos = 2\n')
    return file


@pytest.fixture(scope="module")
def small_camera(workdir: Path, two: Path) -> Path:
    """*two* with a 160 x 120 camera and a 1 s timeout (so a rollout ends quickly)."""
    file = workdir / "small-camera.toml"
    file.write_text(
        f'extends = "{two}"\n[camera]\nwidth = 160\nheight = 120\ncx = 79.5\ncy = 59.5\n'
        "[setup]\ntimeout_s = 1.0\n"
    )
    return file


@pytest.fixture(scope="module")
def recorded(workdir: Path, two: Path) -> Path:
    out = workdir / "demos"
    assert main(["demos", str(two), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def fitted(workdir: Path, recorded: Path) -> Path:
    out = workdir / "policy"
    assert main(["fit", str(recorded), "--out", str(out), "-k", "1"]) == 0
    return out


@pytest.fixture
def demos(recorded: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(recorded, tmp_path / "demos"))


def key_of(scenario_file: Path) -> str:
    return demo_parameters_key(load(scenario_file))


def test_demos_of_another_scenario_are_not_mixed_in(
    demos: Path, two: Path, small_camera: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = (demos / "dataset.json").read_bytes()
    capsys.readouterr()
    assert main(["demos", str(small_camera), "--out", str(demos)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert str(demos / "dataset.json") in err
    assert key_of(two)[:16] in err
    assert key_of(small_camera)[:16] in err
    assert "camera.width: 320 -> 160" in err
    assert "--out" in err
    assert (demos / "dataset.json").read_bytes() == before
    assert [p.name for p in list_episodes(demos)] == ["demo_000000", "demo_000001"]
    assert len(list((demos / "traces").iterdir())) == 2


def test_fit_refuses_a_mixed_dataset_unless_allowed(
    demos: Path, two: Path, small_camera: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    episode = demos / "episodes" / "demo_000001" / "episode.json"
    meta = json.loads(episode.read_text())
    meta["extra"]["demo_parameters_key"] = key_of(small_camera)
    episode.write_text(json.dumps(meta))
    out = tmp_path / "policy"
    capsys.readouterr()
    assert main(["fit", str(demos), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("latsim fit: processing")
    assert err.count("latsim: error:") == 1
    assert str(demos) in err
    assert "demo_000001" in err
    assert key_of(two)[:16] in err
    assert key_of(small_camera)[:16] in err
    assert "--allow-mismatch" in err
    assert not out.exists()
    assert main(["fit", str(demos), "--out", str(out), "--allow-mismatch"]) == 0
    assert "latsim: warning:" in capsys.readouterr().err
    problems = KNNPolicy.load(out).metadata["provenance_problems"]
    assert len(problems) == 1
    assert "demo_000001" in problems[0]


def test_fit_refuses_a_shrunk_dataset_unless_allowed(
    demos: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    shutil.rmtree(demos / "episodes" / "demo_000001")
    out = tmp_path / "policy"
    capsys.readouterr()
    assert main(["fit", str(demos), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "expects 2 episodes" in err
    assert "found 1" in err
    assert "missing demo_000001" in err
    assert "--allow-mismatch" in err
    assert main(["fit", str(demos), "--out", str(out), "--allow-mismatch", "-k", "1"]) == 0
    captured = capsys.readouterr()
    assert "missing demo_000001" in captured.err
    assert "on 1 episodes" in captured.out


def test_fit_checks_the_output_directory_before_processing(
    demos: Path, fitted: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (demos / "episodes" / "demo_000000" / "frames.parquet").unlink()
    capsys.readouterr()
    assert main(["fit", str(demos), "--out", str(fitted)]) == 2
    assert "already exists" in capsys.readouterr().err


def test_policy_json_records_the_datasets_provenance(fitted: Path, two: Path) -> None:
    scenario = load(two)
    metadata = json.loads((fitted / POLICY_FILE).read_text())["metadata"]
    assert metadata["demo_parameters_key"] == demo_parameters_key(scenario)
    assert digest(metadata["demo_parameters"]) == demo_parameters_key(scenario)
    assert metadata["demos_key"] == demos_key(scenario)
    assert metadata["dataset"] == "smoke-demos"
    assert metadata["dataset_code_version"] == metadata["code_version"] == code_version()
    assert metadata["episodes"] == ["demo_000000", "demo_000001"]
    assert metadata["expected_episodes"] == 2
    assert metadata["provenance_problems"] == []
    assert len(metadata["demos_sha256"]) == 64


def test_rollout_refuses_a_policy_fitted_for_another_camera_unless_allowed(
    fitted: Path, two: Path, small_camera: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run.parquet"
    args = ["rollout", str(small_camera), "--strategy", "be", "--policy", str(fitted)]
    capsys.readouterr()
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    (line,) = [x for x in err.splitlines() if x.startswith("latsim: error:")]
    assert str(fitted / POLICY_FILE) in line
    assert key_of(two)[:16] in line
    assert key_of(small_camera)[:16] in line
    assert "camera.width: 320 -> 160" in line
    assert "camera.height: 240 -> 120" in line
    assert "--allow-mismatch" in line
    assert not out.exists()
    assert main([*args, "--out", str(out), "--allow-mismatch", "--no-camera"]) == 0
    assert "latsim: warning:" in capsys.readouterr().err
    assert out.exists()


def test_rollout_refuses_a_policy_that_records_no_demo_parameters_key(
    fitted: Path, two: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    old = Path(shutil.copytree(fitted, tmp_path / "old-policy"))
    document = json.loads((old / POLICY_FILE).read_text())
    for key in ("demo_parameters_key", "demo_parameters", "code_version"):
        document["metadata"].pop(key, None)
    (old / POLICY_FILE).write_text(json.dumps(document))
    capsys.readouterr()
    code = main(
        [
            "rollout",
            str(two),
            "--strategy",
            "be",
            "--policy",
            str(old),
            "--out",
            str(tmp_path / "x.parquet"),
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "records no demo_parameters_key" in err
    assert str(old / POLICY_FILE) in err
    assert key_of(two)[:16] in err
    assert "--allow-mismatch" in err


def test_a_policy_of_the_scenario_passes_and_another_code_version_only_warns(
    fitted: Path, two: Path
) -> None:
    scenario: Scenario = load(two)
    metadata = KNNPolicy.load(fitted).metadata
    file = fitted / POLICY_FILE
    assert check_policy_matches(scenario, metadata, file) == []
    metadata["code_version"] = "0.0.1+src.000000000000"
    (warning,) = check_policy_matches(scenario, metadata, file)
    assert "0.0.1+src.000000000000" in warning
    assert code_version() in warning
