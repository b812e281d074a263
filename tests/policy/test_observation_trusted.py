"""Observation.trusted: the constructor's result without its checks and copies."""

from __future__ import annotations

import numpy as np

from latsim.policy import Observation


def test_trusted_holds_the_arrays_it_is_given() -> None:
    vector, anchor = np.arange(5.0), np.arange(3.0)
    vector.setflags(write=False)
    anchor.setflags(write=False)
    trusted = Observation.trusted(0.25, vector, anchor)
    checked = Observation(t_obs=0.25, vector=vector, anchor=anchor)
    assert trusted.vector is vector  # not copied
    assert trusted.anchor is anchor
    assert trusted.t_obs == checked.t_obs
    assert trusted.vector.tobytes() == checked.vector.tobytes()
    assert trusted.anchor.tobytes() == checked.anchor.tobytes()
    assert repr(trusted) == repr(checked)
