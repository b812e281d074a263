"""Scenario loader: round trips, one test per error kind, extends, hashing, describe."""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import pytest
from hypothesis import given
from hypothesis import strategies as st

from latsim.config import (
    Problem,
    content_hash,
    deep_merge,
    describe,
    load_scenario,
    param,
    parse_mapping,
    read_scenario,
    section,
    to_mapping,
)
from latsim.errors import ConfigError


@dataclass(frozen=True, slots=True, kw_only=True)
class Latency:
    model: Literal["fixed", "normal", "lognormal"] = param(
        "fixed", doc="latency model", source="paper §Inference"
    )
    mean_s: float = param(0.1, unit="s", minimum=0.0)
    spikes_s: tuple[float, ...] = param((), unit="s", minimum=0.0)


@dataclass(frozen=True, slots=True, kw_only=True)
class Controller:
    kp_per_s: float = param(
        unit="1/s", exclusive_minimum=0.0, maximum=50.0, source="EGM manual", doc="gain"
    )
    cycles: int = param(3, minimum=1)
    filter: str = param("lowpass", choices=("none", "lowpass"))
    home_m: tuple[float, float, float] = param((0.0, 0.0, 1.0), unit="m")
    force_limit_n: float | None = param(None, unit="N", minimum=0.0)
    enabled: bool = True
    latency: Latency = section(Latency)


@dataclass(frozen=True, slots=True, kw_only=True)
class Waypoint:
    t_s: float = param(unit="s", minimum=0.0)
    z_m: float = param(0.0, unit="m")


@dataclass(frozen=True, slots=True, kw_only=True)
class Scenario:
    name: str = param(doc="scenario name")
    controller: Controller
    waypoints: tuple[Waypoint, ...] = ()
    seeds: list[int] = param([0], min_length=1)


@dataclass(frozen=True, slots=True, kw_only=True)
class Window:
    start_s: float = param(0.0, unit="s")
    stop_s: float = param(1.0, unit="s")

    def __post_init__(self) -> None:
        if not self.start_s < self.stop_s:
            raise ConfigError(f"start_s must be < stop_s, got {self.start_s} >= {self.stop_s}")


@dataclass(frozen=True, slots=True, kw_only=True)
class WithWindow:
    window: Window = section(Window)


FULL_TOML = """\
name = "paper"
seeds = [1, 2, 3]

[controller]
kp_per_s = 20        # 1/s, an integer is accepted for a float
cycles = 4
filter = "none"
home_m = [0.5, -0.25, 1]
force_limit_n = 150.0
enabled = false

[controller.latency]
model = "normal"
mean_s = 0.2
spikes_s = [0.5, 1.5]

[[waypoints]]
t_s = 0.0

[[waypoints]]
t_s = 1.5
z_m = -0.01
"""

FULL = Scenario(
    name="paper",
    seeds=[1, 2, 3],
    controller=Controller(
        kp_per_s=20.0,
        cycles=4,
        filter="none",
        home_m=(0.5, -0.25, 1.0),
        force_limit_n=150.0,
        enabled=False,
        latency=Latency(model="normal", mean_s=0.2, spikes_s=(0.5, 1.5)),
    ),
    waypoints=(Waypoint(t_s=0.0), Waypoint(t_s=1.5, z_m=-0.01)),
)

MINIMAL_TOML = 'name = "m"\n[controller]\nkp_per_s = 5.0\n'


def write(directory: Path, name: str, text: str) -> Path:
    path = directory / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def load_error(path: Path, schema: type = Scenario) -> str:
    with pytest.raises(ConfigError) as info:
        load_scenario(path, schema)
    return str(info.value)


# --- round trips ---------------------------------------------------------------------------


def test_full_file_loads_into_the_expected_tree(tmp_path: Path) -> None:
    loaded = load_scenario(write(tmp_path, "full.toml", FULL_TOML), Scenario)
    assert loaded == FULL
    assert type(loaded.controller.kp_per_s) is float
    assert type(loaded.controller.home_m[2]) is float
    assert isinstance(loaded.seeds, list)


def test_omitted_keys_take_the_declared_defaults(tmp_path: Path) -> None:
    loaded = load_scenario(write(tmp_path, "m.toml", MINIMAL_TOML), Scenario)
    assert loaded == Scenario(name="m", controller=Controller(kp_per_s=5.0))
    assert loaded.controller.latency == Latency(model="fixed", mean_s=0.1, spikes_s=())
    assert loaded.controller.force_limit_n is None
    assert loaded.seeds == [0]


def test_to_mapping_is_plain_and_round_trips() -> None:
    mapping = to_mapping(FULL)
    assert mapping == {
        "name": "paper",
        "seeds": [1, 2, 3],
        "controller": {
            "kp_per_s": 20.0,
            "cycles": 4,
            "filter": "none",
            "home_m": [0.5, -0.25, 1.0],
            "force_limit_n": 150.0,
            "enabled": False,
            "latency": {"model": "normal", "mean_s": 0.2, "spikes_s": [0.5, 1.5]},
        },
        "waypoints": [{"t_s": 0.0, "z_m": 0.0}, {"t_s": 1.5, "z_m": -0.01}],
    }
    assert parse_mapping(mapping, Scenario) == FULL
    without_limit = to_mapping(Scenario(name="m", controller=Controller(kp_per_s=5.0)))
    assert "force_limit_n" not in without_limit["controller"]


def test_to_mapping_rejects_a_non_dataclass() -> None:
    with pytest.raises(ConfigError, match="expected a scenario dataclass instance"):
        to_mapping({"name": "x"})


# --- every error kind names the file, the dotted key and what is allowed --------------------

CONTROLLER = "[controller]\nkp_per_s = 5.0\n"

ERROR_CASES = [
    pytest.param(
        'name = "x"\n' + CONTROLLER + "cylces = 2\n",
        "controller.cylces",
        [
            "unknown key",
            "did you mean 'cycles'?",
            "allowed keys in 'controller': kp_per_s, cycles",
        ],
        id="unknown-key-with-suggestion",
    ),
    pytest.param(
        'name = "x"\ncolour = 1\n' + CONTROLLER,
        "colour",
        ["unknown key;", "allowed keys in the top level: name, controller, waypoints, seeds"],
        id="unknown-top-level-key",
    ),
    pytest.param(
        'name = "x"\n[controller]\ncycles = 2\n',
        "controller.kp_per_s",
        ["missing required key", "expected a float in 1/s"],
        id="missing-required-key",
    ),
    pytest.param(
        'name = "x"\n[controller]\nkp_per_s = "abc"\n',
        "controller.kp_per_s",
        ["expected a float in 1/s, got string 'abc'"],
        id="string-for-float",
    ),
    pytest.param(
        'name = "x"\n[controller]\nkp_per_s = true\n',
        "controller.kp_per_s",
        ["expected a float in 1/s, got boolean true"],
        id="bool-for-float",
    ),
    pytest.param(
        'name = "x"\n' + CONTROLLER + "cycles = 2.5\n",
        "controller.cycles",
        ["expected an integer, got float 2.5"],
        id="float-for-int",
    ),
    pytest.param(
        'name = "x"\n' + CONTROLLER + "cycles = false\n",
        "controller.cycles",
        ["expected an integer, got boolean false"],
        id="bool-for-int",
    ),
    pytest.param(
        'name = "x"\n' + CONTROLLER + "enabled = 1\n",
        "controller.enabled",
        ["expected a boolean (true or false), got integer 1"],
        id="int-for-bool",
    ),
    pytest.param(
        "name = 1979-05-27\n" + CONTROLLER,
        "name",
        ["expected a string, got date 1979-05-27"],
        id="date-for-string",
    ),
    pytest.param(
        'name = "x"\n' + CONTROLLER + "cycles = 0\n",
        "controller.cycles",
        ["must be >= 1, got 0"],
        id="below-minimum-int",
    ),
    pytest.param(
        'name = "x"\n' + CONTROLLER + "[controller.latency]\nmean_s = -0.1\n",
        "controller.latency.mean_s",
        ["must be >= 0 s, got -0.1"],
        id="below-minimum-float",
    ),
    pytest.param(
        'name = "x"\n[controller]\nkp_per_s = 0\n',
        "controller.kp_per_s",
        ["must be > 0 1/s and <= 50 1/s, got 0"],
        id="exclusive-minimum",
    ),
    pytest.param(
        'name = "x"\n[controller]\nkp_per_s = 50.5\n',
        "controller.kp_per_s",
        ["must be > 0 1/s and <= 50 1/s, got 50.5"],
        id="above-maximum",
    ),
    pytest.param(
        'name = "x"\n[controller]\nkp_per_s = nan\n',
        "controller.kp_per_s",
        ["expected a finite float in 1/s, got nan"],
        id="nan",
    ),
    pytest.param(
        'name = "x"\n' + CONTROLLER + "force_limit_n = -1\n",
        "controller.force_limit_n",
        ["must be >= 0 N, got -1"],
        id="optional-out-of-range",
    ),
    pytest.param(
        'name = "x"\n' + CONTROLLER + '[controller.latency]\nmodel = "gamma"\n',
        "controller.latency.model",
        ["got string 'gamma'", "allowed: 'fixed', 'normal', 'lognormal'"],
        id="literal-choice",
    ),
    pytest.param(
        'name = "x"\n' + CONTROLLER + "[controller.latency]\nmodel = 1\n",
        "controller.latency.model",
        ["got integer 1", "allowed: 'fixed', 'normal', 'lognormal'"],
        id="literal-wrong-type",
    ),
    pytest.param(
        'name = "x"\n' + CONTROLLER + 'filter = "notch"\n',
        "controller.filter",
        ["got string 'notch'", "allowed: 'none', 'lowpass'"],
        id="declared-choices",
    ),
    pytest.param(
        'name = "x"\n' + CONTROLLER + "home_m = [1.0, 2.0]\n",
        "controller.home_m",
        ["expected an array of 3 floats in m, got 2 elements"],
        id="fixed-length",
    ),
    pytest.param(
        'name = "x"\n' + CONTROLLER + "home_m = 1.0\n",
        "controller.home_m",
        ["expected an array of 3 floats in m, got float 1.0"],
        id="scalar-for-array",
    ),
    pytest.param(
        'name = "x"\n' + CONTROLLER + "[controller.latency]\nspikes_s = [0.5, -1]\n",
        "controller.latency.spikes_s[1]",
        ["must be >= 0 s, got -1"],
        id="array-element-range",
    ),
    pytest.param(
        'name = "x"\nseeds = []\n' + CONTROLLER,
        "seeds",
        ["expected an array of integers with at least 1 elements, got 0"],
        id="min-length",
    ),
    pytest.param(
        'name = "x"\ncontroller = 3\n',
        "controller",
        ["expected a table with keys kp_per_s, cycles", "got integer 3"],
        id="scalar-for-table",
    ),
    pytest.param(
        'name = "x"\n' + CONTROLLER + "[[waypoints]]\nt_s = 1.0\n[[waypoints]]\nt_s = -2.0\n",
        "waypoints[1].t_s",
        ["must be >= 0 s, got -2"],
        id="array-of-tables-element",
    ),
    pytest.param(
        'name = "x"\n' + CONTROLLER + "[[waypoints]]\nz_m = 1.0\n",
        "waypoints[0].t_s",
        ["missing required key, expected a float in s"],
        id="array-of-tables-missing",
    ),
]


@pytest.mark.parametrize(("text", "key", "fragments"), ERROR_CASES)
def test_each_error_names_file_key_and_what_is_allowed(
    tmp_path: Path, text: str, key: str, fragments: list[str]
) -> None:
    path = write(tmp_path, "bad.toml", text)
    message = load_error(path)
    assert message.startswith(f"{path}: {key}: "), message
    for fragment in fragments:
        assert fragment in message, message


def test_all_problems_of_a_file_are_reported_together(tmp_path: Path) -> None:
    text = 'name = 2\n[controller]\nkp_per_s = -1\ncycles = "many"\n'
    path = write(tmp_path, "bad.toml", text)
    lines = load_error(path).splitlines()
    assert lines[0] == "3 problems in the scenario:"
    assert lines[1:] == [
        f"  {path}: name: expected a string, got integer 2",
        f"  {path}: controller.kp_per_s: must be > 0 1/s and <= 50 1/s, got -1",
        f"  {path}: controller.cycles: expected an integer, got string 'many'",
    ]


def test_post_init_checks_are_reported_with_file_and_table_key(tmp_path: Path) -> None:
    path = write(tmp_path, "w.toml", "[window]\nstart_s = 2.0\n")
    message = load_error(path, WithWindow)
    assert message == f"{path}: window: start_s must be < stop_s, got 2.0 >= 1.0"


def test_parse_mapping_names_the_given_source() -> None:
    with pytest.raises(ConfigError) as info:
        parse_mapping({"name": "x", "controller": {"kp_per_s": "fast"}}, Scenario, "grid[3]")
    assert (
        str(info.value)
        == "grid[3]: controller.kp_per_s: expected a float in 1/s, got string 'fast'"
    )


def test_toml_syntax_error_names_file_line_and_column(tmp_path: Path) -> None:
    path = write(tmp_path, "syntax.toml", 'name = "x"\n[controller]\nkp_per_s = = 3\n')
    message = load_error(path)
    assert message.startswith(f"{path}: invalid TOML: ")
    assert "line 3, column 12" in message


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.toml"
    assert load_error(path) == f"{path}: scenario file not found"


# --- extends -------------------------------------------------------------------------------


def test_extends_deep_merges_and_the_child_wins(tmp_path: Path) -> None:
    write(tmp_path, "base/paper.toml", FULL_TOML)
    child = write(
        tmp_path,
        "variants/factory.toml",
        'extends = "../base/paper.toml"\nname = "factory"\nseeds = [9]\n'
        '[controller]\nkp_per_s = 5.0\n[controller.latency]\nmodel = "fixed"\n',
    )
    loaded = load_scenario(child, Scenario)
    latency = Latency(model="fixed", mean_s=0.2, spikes_s=(0.5, 1.5))
    controller = Controller(
        kp_per_s=5.0,
        cycles=4,
        filter="none",
        home_m=(0.5, -0.25, 1.0),
        force_limit_n=150.0,
        enabled=False,
        latency=latency,
    )
    expected = Scenario(name="factory", seeds=[9], controller=controller, waypoints=FULL.waypoints)
    assert loaded == expected


def test_extends_chains_and_replaces_arrays(tmp_path: Path) -> None:
    write(tmp_path, "a.toml", FULL_TOML)
    write(tmp_path, "b.toml", 'extends = "a.toml"\n[controller]\ncycles = 7\n')
    c = write(tmp_path, "c.toml", 'extends = "b.toml"\n[[waypoints]]\nt_s = 9.0\n')
    loaded = load_scenario(c, Scenario)
    assert loaded.controller.cycles == 7
    assert loaded.controller.kp_per_s == 20.0
    assert loaded.waypoints == (Waypoint(t_s=9.0),)
    assert "extends" not in read_scenario(c)


def test_errors_name_the_file_the_bad_key_came_from(tmp_path: Path) -> None:
    parent = write(tmp_path, "parent.toml", 'name = "x"\n[controller]\nkp_per_s = -3.0\n')
    child = write(tmp_path, "child.toml", 'extends = "parent.toml"\n[controller]\ncycles = 0\n')
    lines = load_error(child).splitlines()
    assert f"  {parent}: controller.kp_per_s: must be > 0 1/s and <= 50 1/s, got -3" in lines
    assert f"  {child}: controller.cycles: must be >= 1, got 0" in lines


@pytest.mark.parametrize(
    ("files", "start", "cycle"),
    [
        ({"a.toml": "b.toml", "b.toml": "a.toml"}, "a.toml", ["a.toml", "b.toml", "a.toml"]),
        ({"self.toml": "self.toml"}, "self.toml", ["self.toml", "self.toml"]),
        (
            {"a.toml": "b.toml", "b.toml": "c.toml", "c.toml": "b.toml"},
            "a.toml",
            ["a.toml", "b.toml", "c.toml", "b.toml"],
        ),
    ],
)
def test_extends_cycles_are_detected(
    tmp_path: Path, files: dict[str, str], start: str, cycle: list[str]
) -> None:
    for name, parent in files.items():
        write(tmp_path, name, f'extends = "{parent}"\n' + MINIMAL_TOML)
    message = load_error(tmp_path / start)
    assert "extends: cycle of extended files: " in message
    assert message.endswith(" -> ".join(str(tmp_path / name) for name in cycle))


def test_extends_errors(tmp_path: Path) -> None:
    child = write(tmp_path, "child.toml", 'extends = "nowhere.toml"\n' + MINIMAL_TOML)
    assert load_error(child) == (
        f"{child}: extends: file 'nowhere.toml' not found (looked for {tmp_path / 'nowhere.toml'})"
    )
    bad = write(tmp_path, "bad.toml", "extends = 3\n" + MINIMAL_TOML)
    assert load_error(bad).startswith(f"{bad}: extends: expected a string")


def test_overrides_win_and_are_named_in_errors(tmp_path: Path) -> None:
    path = write(tmp_path, "m.toml", MINIMAL_TOML)
    loaded = load_scenario(path, Scenario, overrides={"controller": {"cycles": 9}})
    assert loaded.controller == Controller(kp_per_s=5.0, cycles=9)
    with pytest.raises(ConfigError, match=r"^overrides: controller\.cycles: must be >= 1, got 0$"):
        load_scenario(path, Scenario, overrides={"controller": {"cycles": 0}})


def test_deep_merge_does_not_mutate_its_inputs() -> None:
    base = {"a": {"b": 1, "c": 2}, "d": [1]}
    override = {"a": {"c": 3}, "d": [2]}
    assert deep_merge(base, override) == {"a": {"b": 1, "c": 3}, "d": [2]}
    assert base == {"a": {"b": 1, "c": 2}, "d": [1]}


# --- property: parse then serialise gives the normalised input ------------------------------

CONTROLLER_DEFAULTS: dict[str, Any] = {
    "cycles": 3,
    "filter": "lowpass",
    "home_m": [0.0, 0.0, 1.0],
    "enabled": True,
}
LATENCY_DEFAULTS: dict[str, Any] = {"model": "fixed", "mean_s": 0.1, "spikes_s": []}


def number(low: float, high: float) -> st.SearchStrategy[float | int]:
    """A value for a float key: an integer or a float inside [low, high]."""
    integers = st.integers(math.ceil(low), math.floor(high))
    return st.one_of(integers, st.floats(low, high, allow_nan=False, allow_infinity=False))


@st.composite
def valid_mappings(draw: st.DrawFn) -> tuple[dict[str, Any], dict[str, Any]]:
    """A valid input mapping with random keys left out, and its normalised form."""
    given_ctl: dict[str, Any] = {"kp_per_s": draw(number(0.0, 50.0).filter(lambda v: v > 0))}
    given_lat: dict[str, Any] = {}
    optional: dict[str, st.SearchStrategy[Any]] = {
        "cycles": st.integers(1, 1000),
        "filter": st.sampled_from(["none", "lowpass"]),
        "home_m": st.lists(number(-2.0, 2.0), min_size=3, max_size=3),
        "force_limit_n": number(0.0, 1e6),
        "enabled": st.booleans(),
    }
    for key, strategy in optional.items():
        if draw(st.booleans()):
            given_ctl[key] = draw(strategy)
    latency: dict[str, st.SearchStrategy[Any]] = {
        "model": st.sampled_from(["fixed", "normal", "lognormal"]),
        "mean_s": number(0.0, 10.0),
        "spikes_s": st.lists(number(0.0, 5.0), max_size=4),
    }
    for key, strategy in latency.items():
        if draw(st.booleans()):
            given_lat[key] = draw(strategy)
    data: dict[str, Any] = {"name": draw(st.text(max_size=8)), "controller": dict(given_ctl)}
    if draw(st.booleans()) or given_lat:
        data["controller"]["latency"] = given_lat

    def floats(value: Any) -> Any:
        return [float(v) for v in value] if isinstance(value, list) else float(value)

    float_keys = {"kp_per_s", "home_m", "force_limit_n", "mean_s", "spikes_s"}
    ctl = {**CONTROLLER_DEFAULTS, **given_ctl}
    ctl = {k: floats(v) if k in float_keys else v for k, v in ctl.items()}
    lat = {**LATENCY_DEFAULTS, **given_lat}
    ctl["latency"] = {k: floats(v) if k in float_keys else v for k, v in lat.items()}
    normalised = {"name": data["name"], "controller": ctl, "waypoints": [], "seeds": [0]}
    return data, normalised


@given(valid_mappings())
def test_to_mapping_of_parsed_mapping_is_the_normalised_mapping(
    case: tuple[dict[str, Any], dict[str, Any]],
) -> None:
    data, normalised = case
    parsed = parse_mapping(data, Scenario)
    assert to_mapping(parsed) == normalised
    assert parse_mapping(to_mapping(parsed), Scenario) == parsed


# --- content hash --------------------------------------------------------------------------


def test_content_hash_is_sha256_of_the_canonical_json() -> None:
    # sorted keys, so reordering the dataclass fields keeps cached results valid
    canonical = '{"mean_s":0.25,"model":"normal","spikes_s":[1.0,2.5]}'
    latency = Latency(model="normal", mean_s=0.25, spikes_s=(1.0, 2.5))
    assert content_hash(latency) == hashlib.sha256(canonical.encode()).hexdigest()


REORDERED_TOML = """\
seeds = [1, 2, 3]
name = "paper"

[[waypoints]]
t_s = 0

[[waypoints]]
z_m = -0.01
t_s = 1.5

[controller.latency]
spikes_s = [0.5, 1.5]
mean_s = 0.2
model = 'normal'

[controller]
enabled = false
force_limit_n = 150
home_m = [0.5, -0.25, 1.0]
filter = "none"
cycles = 4
kp_per_s = 20.0
"""


def test_content_hash_ignores_key_order_and_int_float_spelling(tmp_path: Path) -> None:
    first = load_scenario(write(tmp_path, "one.toml", FULL_TOML), Scenario)
    second = load_scenario(write(tmp_path, "two.toml", REORDERED_TOML), Scenario)
    assert first == second
    assert content_hash(first) == content_hash(second)
    assert len(content_hash(first)) == 64


def test_content_hash_changes_when_any_value_changes() -> None:
    base = content_hash(FULL)
    nudged = replace(FULL.controller, kp_per_s=20.000000001)
    deeper = replace(FULL.controller, latency=replace(FULL.controller.latency, spikes_s=(0.5,)))
    assert content_hash(replace(FULL, controller=nudged)) != base
    assert content_hash(replace(FULL, controller=deeper)) != base
    assert content_hash(replace(FULL, seeds=[1, 2])) != base
    assert content_hash(replace(FULL, waypoints=FULL.waypoints[:1])) != base
    assert content_hash(replace(FULL, seeds=[1, 2, 3])) == base
    built_with_an_int = replace(FULL, controller=replace(FULL.controller, kp_per_s=20))
    assert content_hash(built_with_an_int) == base


# --- describe and schema mistakes ----------------------------------------------------------


def test_describe_lists_every_key_with_type_default_unit_range_source() -> None:
    table = describe(Scenario)
    lines = table.splitlines()
    assert lines[0] == "| key | type | default | unit | allowed | source | meaning |"
    assert "| `name` | str | required |  |  |  | scenario name |" in lines
    assert (
        "| `controller.kp_per_s` | float | required | 1/s | > 0 1/s and <= 50 1/s "
        "| EGM manual | gain |" in lines
    )
    assert "| `controller.home_m` | float[3] | `[0.0, 0.0, 1.0]` | m |  |  |  |" in lines
    assert "| `controller.force_limit_n` | float (optional) | omitted | N | >= 0 N |  |  |" in lines
    assert (
        "| `controller.latency.model` | str | `'fixed'` |  | 'fixed', 'normal', 'lognormal' "
        "| paper §Inference | latency model |" in lines
    )
    assert "| `controller.latency.spikes_s` | float[] | `[]` | s | >= 0 s |  |  |" in lines
    assert "| `waypoints[].t_s` | float | required | s | >= 0 s |  |  |" in lines
    assert "| `seeds` | int[] | `[0]` |  | length >= 1 |  |  |" in lines
    assert len(lines) == 2 + 13


@dataclass(slots=True)
class NotFrozen:
    x: float = 1.0


@dataclass(frozen=True, slots=True)
class DictField:
    x: dict[str, float]


@dataclass(frozen=True, slots=True)
class OptionalWithValue:
    x: float | None = 1.0


@dataclass(frozen=True, slots=True)
class BoundsOnString:
    x: str = param("a", minimum=0.0)


@dataclass(frozen=True, slots=True)
class NestedMistake:
    inner: DictField | None = None


@dataclass(frozen=True, slots=True)
class OptionalTable:
    window: Window | None = None


def test_optional_table_is_none_when_omitted_and_round_trips() -> None:
    assert parse_mapping({}, OptionalTable) == OptionalTable(window=None)
    given = parse_mapping({"window": {"stop_s": 3}}, OptionalTable)
    assert given == OptionalTable(window=Window(start_s=0.0, stop_s=3.0))
    assert to_mapping(given) == {"window": {"start_s": 0.0, "stop_s": 3.0}}
    assert to_mapping(OptionalTable()) == {}


@pytest.mark.parametrize(
    ("schema", "fragment"),
    [
        (NotFrozen, "NotFrozen: the dataclass must be frozen"),
        (DictField, "DictField.x: unsupported annotation"),
        (OptionalWithValue, "OptionalWithValue.x: an optional key must default to None"),
        (BoundsOnString, "BoundsOnString.x: bounds apply only to numbers"),
        (NestedMistake, "DictField.x: unsupported annotation"),
    ],
)
def test_schema_mistakes_are_reported(schema: type, fragment: str) -> None:
    with pytest.raises(ConfigError, match=r"^schema ") as info:
        parse_mapping({}, schema)
    assert fragment in str(info.value)


# --- cross-key checks ----------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class Span:
    start_s: float = param(0.0, unit="s")
    stop_s: float = param(1.0, unit="s")
    steps: int = param(1, minimum=1)

    def checks(self) -> Iterator[Problem]:
        if not self.start_s < self.stop_s:
            yield ("start_s", "stop_s"), f"expected start < stop, got {self.start_s:g} s"


@dataclass(frozen=True, slots=True, kw_only=True)
class WithSpan:
    label: str = param("x")
    span: Span = section(Span)
    other: Latency = section(Latency)

    def checks(self) -> Iterator[Problem]:
        if self.span.steps > len(self.label):
            yield "span.steps", f"must be <= the length of label, got {self.span.steps}"
        if self.label == "bad":
            yield "label", f"expected anything but 'bad', got {self.label!r}"


def test_checks_hook_reports_file_and_dotted_key_in_the_loader_format(tmp_path: Path) -> None:
    path = write(tmp_path, "s.toml", "[span]\nstart_s = 2.0\n")
    message = load_error(path, WithSpan)
    assert message == f"{path}: span.start_s, span.stop_s: expected start < stop, got 2 s"


def test_checks_of_the_top_level_name_nested_keys_and_report_all_at_once(tmp_path: Path) -> None:
    path = write(tmp_path, "s.toml", 'label = "bad"\n[span]\nsteps = 5\n')
    assert load_error(path, WithSpan).splitlines() == [
        "2 problems in the scenario:",
        f"  {path}: span.steps: must be <= the length of label, got 5",
        f"  {path}: label: expected anything but 'bad', got 'bad'",
    ]


def test_checks_problems_come_with_the_other_problems_of_the_file(tmp_path: Path) -> None:
    text = "[span]\nstart_s = 3.0\n[other]\nmean_s = -1.0\n"
    lines = load_error(write(tmp_path, "s.toml", text), WithSpan).splitlines()
    assert lines[0] == "2 problems in the scenario:"
    assert any("span.start_s, span.stop_s: expected start < stop" in line for line in lines)
    assert any("other.mean_s: must be >= 0 s" in line for line in lines)


def test_checks_name_the_extended_file_that_set_the_keys(tmp_path: Path) -> None:
    base = write(tmp_path, "base.toml", "[span]\nstart_s = 5.0\n")
    child = write(tmp_path, "child.toml", 'extends = "base.toml"\nlabel = "long label"\n')
    assert load_error(child, WithSpan).startswith(f"{base}: span.start_s, span.stop_s: ")


def test_checks_prefer_the_loaded_file_when_it_set_any_of_the_keys(tmp_path: Path) -> None:
    write(tmp_path, "base.toml", "[span]\nstart_s = 0.5\n")
    child = write(tmp_path, "child.toml", 'extends = "base.toml"\n[span]\nstop_s = 0.2\n')
    assert load_error(child, WithSpan).startswith(f"{child}: span.start_s, span.stop_s: ")


def test_valid_values_pass_the_checks(tmp_path: Path) -> None:
    path = write(tmp_path, "s.toml", 'label = "abc"\n[span]\nstart_s = 0.5\nsteps = 3\n')
    assert load_scenario(path, WithSpan).span == Span(start_s=0.5, steps=3)
