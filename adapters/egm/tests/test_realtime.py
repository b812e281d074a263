"""Optional SCHED_FIFO for the reply loop and the virtual controller: refused is a warning, never
an error, and leaving restores the policy the thread had."""

from __future__ import annotations

import os

import pytest

from latsim_egm.cli import UsageError, build_parser
from latsim_egm.realtime import enter_fifo


def test_no_priority_changes_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    def forbidden(*_: object) -> None:
        raise AssertionError("sched_setscheduler called without a priority")

    monkeypatch.setattr(os, "sched_setscheduler", forbidden, raising=False)
    scheduling = enter_fifo(None)
    assert scheduling.restore is None
    assert scheduling.warning is None
    scheduling.leave()


def test_a_refused_priority_is_a_warning_naming_it(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse, raising=False)
    scheduling = enter_fifo(10)
    assert scheduling.restore is None
    assert scheduling.warning is not None
    assert "realtime priority 10: refused" in scheduling.warning
    scheduling.leave()  # nothing to restore, nothing raised


def test_a_platform_without_sched_fifo_is_a_warning(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delattr(os, "sched_setscheduler", raising=False)
    scheduling = enter_fifo(5)
    assert scheduling.warning == "realtime priority 5: no SCHED_FIFO on this platform"


@pytest.mark.skipif(not hasattr(os, "sched_getscheduler"), reason="Linux scheduling API")
def test_leave_restores_the_policy_the_thread_had(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[int, int, int]] = []

    def record(pid: int, policy: int, param: os.sched_param) -> None:
        calls.append((pid, policy, param.sched_priority))

    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    monkeypatch.setattr(os, "sched_setscheduler", record)
    scheduling = enter_fifo(20)
    assert scheduling.warning is None
    scheduling.leave()
    assert calls == [(0, os.SCHED_FIFO, 20), (0, *before)]


@pytest.mark.parametrize("command", [["run"], ["virtual-controller"]])
def test_the_priority_flag_takes_1_to_99(command: list[str]) -> None:
    required = (
        ["--strategy", "lae", "--policy", "path", "--out", "t.parquet", "--listen", "x:1"]
        if command == ["run"]
        else ["--sensor", "127.0.0.1:1"]
    )
    parser = build_parser()
    args = parser.parse_args([*command, *required, "--realtime-priority", "99"])
    assert args.realtime_priority == 99
    assert parser.parse_args([*command, *required]).realtime_priority is None
    for bad in ("0", "100"):
        with pytest.raises(UsageError, match="--realtime-priority"):
            parser.parse_args([*command, *required, "--realtime-priority", bad])
