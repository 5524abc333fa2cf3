"""The generic loader: safe YAML into msgspec Structs, every problem with field path and line."""

from __future__ import annotations

from collections.abc import Iterable
from enum import Enum
from pathlib import Path
from typing import Annotated, Literal

import msgspec
import pytest
from msgspec import Meta

from geoavoid_mav.errors import ConfigError, ExitCode
from geoavoid_mav.files import (
    MAX_FILE_BYTES,
    FieldPath,
    format_field_path,
    load_yaml_struct,
    load_yaml_struct_text,
    parse_yaml_text,
)


class Colour(Enum):
    RED = "red"
    BLUE = "blue"


class Motor(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    kv: Annotated[float, Meta(gt=0.0)]
    poles: Annotated[int, Meta(ge=2, le=40)] = 14


class Vehicle(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """A stand-in for another module's Struct (the SITL's vehicle file, the service config)."""

    name: str
    mass_kg: Annotated[float, Meta(gt=0.0)]
    colour: Colour = Colour.RED
    armed: bool = False
    layout: Literal["x", "plus"] = "x"
    motors: Annotated[tuple[Motor, ...], Meta(min_length=1)] = (Motor(kv=920.0),)
    offsets_m: tuple[float, float] = (0.0, 0.0)
    tags: dict[str, str] = {}
    note: str | None = None

    def field_problems(self) -> Iterable[tuple[FieldPath, str]]:
        if self.layout == "plus" and len(self.motors) != 4:
            yield ("motors",), f"a plus layout needs 4 motors, got {len(self.motors)}"


def problems_of(text: str, struct_type: type = Vehicle) -> tuple[str, ...]:
    with pytest.raises(ConfigError) as info:
        load_yaml_struct_text(text, struct_type, "v.yaml", what="vehicle file")
    assert info.value.exit_code == ExitCode.BAD_INPUT
    return info.value.problems


def test_valid_text_builds_the_frozen_struct() -> None:
    text = (
        "name: quad\n"
        "mass_kg: 1\n"
        "colour: blue\n"
        "armed: true\n"
        "motors:\n"
        "  - {kv: 920, poles: 12}\n"
        "  - kv: 880.5\n"
        "offsets_m: [0.1, -0.2]\n"
        "tags: {frame: f450}\n"
    )
    v = load_yaml_struct_text(text, Vehicle, "v.yaml", what="vehicle file")
    assert v == Vehicle(
        name="quad",
        mass_kg=1.0,
        colour=Colour.BLUE,
        armed=True,
        motors=(Motor(kv=920.0, poles=12), Motor(kv=880.5)),
        offsets_m=(0.1, -0.2),
        tags={"frame": "f450"},
    )
    assert type(v.mass_kg) is float
    with pytest.raises(AttributeError):
        v.mass_kg = 2.0  # type: ignore[misc]


def test_several_problems_at_once_each_with_line_and_path() -> None:
    text = (
        "name: 7\n"  # 1
        "mass_kg: -1\n"  # 2
        "colour: green\n"  # 3
        "armed: yes please\n"  # 4
        "motors:\n"  # 5
        "  - {kv: 920, poles: 1}\n"  # 6
        "  - {kv: abc}\n"  # 7
        "  - {kv: 1, pols: 3}\n"  # 8
        "offsets_m: [1, 2, 3]\n"  # 9
        "layout: hex\n"  # 10
        "masss_kg: 3\n"  # 11
    )
    assert problems_of(text) == (
        "v.yaml:1: name: expected a string, got 7; quote it to make it a string",
        "v.yaml:2: mass_kg: must be > 0, got -1",
        "v.yaml:3: colour: expected one of red, blue, got 'green'",
        "v.yaml:4: armed: expected true or false, got 'yes please'",
        "v.yaml:6: motors[0].poles: must be >= 2, got 1",
        "v.yaml:7: motors[1].kv: expected a number, got 'abc'",
        "v.yaml:8: motors[2].pols: unknown key 'pols'; did you mean 'poles'?",
        "v.yaml:9: offsets_m: expected a list of 2 items, got a list of 3 items",
        "v.yaml:10: layout: expected one of plus, x, got 'hex'",
        "v.yaml:11: masss_kg: unknown key 'masss_kg'; did you mean 'mass_kg'?",
    )


def test_message_headline_counts_the_problems() -> None:
    with pytest.raises(ConfigError) as info:
        load_yaml_struct_text("mass_kg: 0\n", Vehicle, "v.yaml", what="vehicle file")
    assert str(info.value) == "v.yaml: 2 problems in the vehicle file"
    assert info.value.problems == (
        "v.yaml:1: name: required, but missing (expected a string)",
        "v.yaml:1: mass_kg: must be > 0, got 0",
    )


def test_unknown_key_without_close_match_lists_the_allowed_keys() -> None:
    (problem,) = problems_of("name: a\nmass_kg: 1\nzzz: 1\n")
    assert problem == (
        "v.yaml:3: zzz: unknown key 'zzz'; allowed: name, mass_kg, colour, armed, layout, "
        "motors, offsets_m, tags, note"
    )


def test_non_finite_numbers_are_rejected() -> None:
    assert problems_of("name: a\nmass_kg: .inf\n") == (
        "v.yaml:2: mass_kg: expected a finite number, got inf",
    )
    assert problems_of("name: a\nmass_kg: .NaN\n") == (
        "v.yaml:2: mass_kg: expected a finite number, got nan",
    )


def test_booleans_are_not_numbers_and_floats_not_integers() -> None:
    assert problems_of("name: a\nmass_kg: true\nmotors: [{kv: 1, poles: 14.0}]\n") == (
        "v.yaml:2: mass_kg: expected a number, got true",
        "v.yaml:3: motors[0].poles: expected an integer, got 14.0",
    )


def test_optional_field_present_is_judged_by_its_type() -> None:
    assert problems_of("name: a\nmass_kg: 1\nnote: [1]\n") == (
        "v.yaml:3: note: expected a string, got a list of 1 item",
    )


def test_self_check_runs_after_the_schema_and_names_its_field() -> None:
    text = "name: a\nmass_kg: 1\nlayout: plus\nmotors:\n  - {kv: 1}\n"
    assert problems_of(text) == ("v.yaml:4: motors: a plus layout needs 4 motors, got 1",)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            "name: !!python/object/apply:os.system [echo hi]\nmass_kg: 1\n",
            "v.yaml:1: name: YAML tag !!python/object/apply:os.system is not allowed",
        ),
        ("name: !Custom a\nmass_kg: 1\n", "v.yaml:1: name: YAML tag !Custom is not allowed"),
        ("name: !!binary aGk=\nmass_kg: 1\n", "v.yaml:1: name: YAML tag !!binary is not allowed"),
        ("name: 2024-01-02\nmass_kg: 1\n", "v.yaml:1: name: dates are not allowed here"),
        ("name: a\nmass_kg: 1:30\n", "v.yaml:2: mass_kg: ambiguous number '1:30'"),
        ("name: a\nmass_kg: 010\n", "v.yaml:2: mass_kg: ambiguous number '010'"),
        ("name: a\nname: b\nmass_kg: 1\n", "v.yaml:2: name: duplicate key (first given on line 1)"),
        ("name: a\n1: b\nmass_kg: 1\n", "v.yaml:2: keys must be names, got 1"),
        (
            "base: &b {kv: 1}\nname: a\nmass_kg: 1\nmotors: [{<<: *b}]\n",
            "v.yaml:4: motors[0]: merge keys (<<) are not supported",
        ),
        ("name: &a [*a]\nmass_kg: 1\n", "v.yaml:1: name[0]: a recursive alias"),
    ],
)
def test_unsafe_or_ambiguous_yaml_is_a_problem_naming_the_line(text: str, expected: str) -> None:
    problems = problems_of(text)
    assert any(p.startswith(expected) for p in problems), problems


def test_forbidden_tag_does_not_hide_other_problems() -> None:
    text = "name: !!python/name:os.system\nmass_kg: -3\n"
    assert problems_of(text) == (
        "v.yaml:1: name: YAML tag !!python/name:os.system is not allowed (plain data only)",
        "v.yaml:2: mass_kg: must be > 0, got -3",
    )


def test_alias_bomb_is_stopped() -> None:
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 7):
        refs = ", ".join([f"*a{i - 1}"] * 10)
        lines.append(f"a{i}: &a{i} [{refs}]")
    (problem,) = problems_of("\n".join(lines) + "\n")
    assert "more than 200000 YAML nodes" in problem


def test_plain_aliases_still_work() -> None:
    text = "name: &n quad\nmass_kg: 1\ntags: {copy: *n}\n"
    assert load_yaml_struct_text(text, Vehicle, "v.yaml").tags == {"copy": "quad"}


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("", "v.yaml: the vehicle file is empty"),
        ("   \n\n", "v.yaml: the vehicle file is empty"),
        ("# only a comment\n", "v.yaml: the vehicle file is empty (only comments)"),
        ("- 1\n- 2\n", "v.yaml:1: expected a mapping of keys at the top level, got a list"),
        ("just words\n", "v.yaml:1: expected a mapping of keys at the top level, got 'just words'"),
        (
            "a: 1\n---\nb: 2\n",
            "v.yaml:2: YAML syntax error (column 1): expected a single document in the stream "
            "(started on line 1), but found another document",
        ),
        ("name: [a\nmass_kg: 1\n", "v.yaml:2: YAML syntax error"),
        ("name: a\n  mass_kg: 1\n", "v.yaml:2: YAML syntax error (column 10)"),
    ],
)
def test_document_level_errors(text: str, expected: str) -> None:
    (problem,) = problems_of(text)
    assert problem.startswith(expected), problem


def test_syntax_error_is_one_line_with_line_and_context() -> None:
    (problem,) = problems_of("name: a\nmotors: [{kv: 1}\nmass_kg: 1\n")
    assert problem.startswith("v.yaml:3: YAML syntax error")
    assert "while parsing a flow sequence (started on line 2)" in problem
    assert "\n" not in problem


def test_load_from_file(tmp_path: Path) -> None:
    path = tmp_path / "quad.yaml"
    path.write_text("name: quad\nmass_kg: 1.12\n")
    assert load_yaml_struct(path, Vehicle, what="vehicle file").mass_kg == 1.12
    path.write_text("name: quad\nmass_kg: x\n")
    with pytest.raises(ConfigError) as info:
        load_yaml_struct(str(path), Vehicle, what="vehicle file")
    assert str(info.value) == f"{path}:2: mass_kg: expected a number, got 'x'"


def test_file_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.yaml: no such vehicle file$"):
        load_yaml_struct(tmp_path / "nope.yaml", Vehicle, what="vehicle file")
    with pytest.raises(ConfigError, match="is a directory, expected a vehicle file"):
        load_yaml_struct(tmp_path, Vehicle, what="vehicle file")
    empty = tmp_path / "empty.yaml"
    empty.write_bytes(b"")
    with pytest.raises(ConfigError, match=r"empty\.yaml: the vehicle file is empty$"):
        load_yaml_struct(empty, Vehicle, what="vehicle file")


def test_size_limit_is_one_mebibyte(tmp_path: Path) -> None:
    head = "name: quad\nmass_kg: 1.0\n"
    exact = tmp_path / "exact.yaml"
    exact.write_text(head + "#" * (MAX_FILE_BYTES - len(head) - 1) + "\n")
    assert exact.stat().st_size == MAX_FILE_BYTES
    assert load_yaml_struct(exact, Vehicle, what="vehicle file").name == "quad"
    over = tmp_path / "over.yaml"
    over.write_text(head + "#" * (MAX_FILE_BYTES - len(head)) + "\n")
    with pytest.raises(ConfigError, match=r"over\.yaml: the vehicle file is larger than 1048576"):
        load_yaml_struct(over, Vehicle, what="vehicle file")


def test_bad_utf8_names_the_byte_and_line(tmp_path: Path) -> None:
    path = tmp_path / "latin1.yaml"
    path.write_bytes(b"name: quad\nmass_kg: 1\nnote: caf\xe9\n")
    with pytest.raises(ConfigError) as info:
        load_yaml_struct(path, Vehicle, what="vehicle file")
    assert str(info.value) == (
        f"{path}:3: byte 31 (0xe9) is not valid UTF-8; save the file as UTF-8 text"
    )


def test_utf8_bom_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "bom.yaml"
    path.write_bytes(b"\xef\xbb\xbfname: caf\xc3\xa9\nmass_kg: 1\n")
    assert load_yaml_struct(path, Vehicle, what="vehicle file").name == "café"


def test_parse_keeps_lines_of_keys_and_items() -> None:
    doc = parse_yaml_text("a:\n  b:\n    - 1\n    - {c: 2}\n", "d.yaml")
    assert doc.data == {"a": {"b": [1, {"c": 2}]}}
    assert doc.key_lines[("a", "b")] == 2
    assert doc.lines[("a", "b", 0)] == 3
    assert doc.line_of(("a", "b", 1, "c")) == 4
    # A path missing from the file falls back to its nearest ancestor.
    assert doc.line_of(("a", "b", 1, "zzz")) == 4
    assert doc.problem(("a", "b", 1, "c"), "bad") == "d.yaml:4: a.b[1].c: bad"


def test_format_field_path() -> None:
    assert format_field_path(("waypoints", 2, "x")) == "waypoints[2].x"
    assert format_field_path((3, "a")) == "[3].a"
    assert format_field_path(()) == ""


def test_yaml_booleans_for_strings_get_a_quoting_hint() -> None:
    assert problems_of("name: no\nmass_kg: 1\n") == (
        "v.yaml:1: name: expected a string, got false; quote it to make it a string",
    )
    assert load_yaml_struct_text("name: 'no'\nmass_kg: 1\n", Vehicle, "v.yaml").name == "no"


def test_null_values_are_named() -> None:
    assert problems_of("name: a\nmass_kg:\n") == (
        "v.yaml:2: mass_kg: expected a number, got nothing (null)",
    )


@pytest.mark.parametrize("loader", ["SafeLoader", "CSafeLoader"])
def test_pure_python_and_libyaml_parsers_agree(
    loader: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    import yaml  # noqa: PLC0415 - only this test swaps the parser

    from geoavoid_mav.files import yaml_struct  # noqa: PLC0415

    if not hasattr(yaml, loader):
        pytest.fail(f"PyYAML has no {loader}")  # the venv's PyYAML is built with libyaml
    monkeypatch.setattr(yaml_struct, "_SafeLoader", getattr(yaml, loader))
    text = (
        "name: !!python/object/apply:os.system [echo hi]\n"
        "mass_kg: 1:30\n"
        "motors:\n"
        "  - {kv: 010}\n"
        "  - {kv: 5, kv: 6}\n"
    )
    assert problems_of(text) == (
        "v.yaml:1: name: YAML tag !!python/object/apply:os.system is not allowed "
        "(plain data only)",
        "v.yaml:2: mass_kg: ambiguous number '1:30' (YAML 1.1 reads it as base 60 or 8); "
        "write a plain decimal number, or quote it for a string",
        "v.yaml:4: motors[0].kv: ambiguous number '010' (YAML 1.1 reads it as base 60 or 8); "
        "write a plain decimal number, or quote it for a string",
        "v.yaml:5: motors[1].kv: duplicate key (first given on line 5)",
    )
    (problem,) = problems_of("name: a\nmotors: [{kv: 1}\nmass_kg: 1\n")
    assert problem.startswith("v.yaml:3: YAML syntax error")
    v = load_yaml_struct_text("name: q\nmass_kg: 1.5e+3\nmotors: [{kv: 1}]\n", Vehicle, "v.yaml")
    assert v.mass_kg == 1500.0
