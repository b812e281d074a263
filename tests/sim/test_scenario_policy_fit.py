"""The paper scenario's ``[policy]`` section fits the very k-NN that ``latsim fit``'s
defaults fit (the arrays byte for byte)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from latsim.fitting import fit_knn_policy
from latsim.policy.knn import ARRAYS_FILE
from latsim.sim.scenario import Scenario


def test_the_scenario_s_policy_section_fits_the_default_policy(
    smoke: Scenario, smoke_demos: Path, tmp_path: Path
) -> None:
    assert (smoke.policy.horizon, smoke.policy.dt_s) == (16, 0.1)  # the paper's, inherited
    fit_knn_policy(smoke_demos, tmp_path / "default")
    fit_knn_policy(smoke_demos, tmp_path / "scenario", processing=smoke.policy.demo_processing())
    with (
        np.load(tmp_path / "default" / ARRAYS_FILE) as a,
        np.load(tmp_path / "scenario" / ARRAYS_FILE) as b,
    ):
        assert sorted(a.files) == sorted(b.files) == ["actions", "observations"]
        for name in a.files:
            assert a[name].dtype == b[name].dtype
            assert a[name].shape == b[name].shape
            assert a[name].tobytes() == b[name].tobytes()
