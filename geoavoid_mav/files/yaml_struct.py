"""Safe YAML loading into frozen msgspec Structs, with every problem named by field and line.

The pipeline, each step usable on its own:

1. ``read_yaml_file`` / ``parse_yaml_text``: bytes -> text -> YAML node tree (PyYAML's
   SafeLoader composer, which keeps line marks) -> plain data (dict, list, str, int, float,
   bool, None) plus a map from each field path to its line. Only the core YAML tags are
   constructed; any other tag (``!!python/object``, ``!custom``, ``!!binary``, dates) is a
   problem naming its line, so nothing in a file can construct an object. Duplicate keys,
   non-string keys, recursive aliases and alias bombs are problems too.
2. ``validate_document``: walks the data against the Struct's msgspec type information and
   collects every problem it can find at once (wrong type, out of range, unknown key with a
   "did you mean" hint, missing field, non-finite number), then converts with
   ``msgspec.convert`` (the final authority), then asks the Struct for its own cross-field
   checks (``SelfChecking``).
3. ``load_yaml_struct`` / ``load_yaml_struct_text``: 1 + 2.

Every problem is one line ``<file>:<line>: <field path>: <what is wrong>``, e.g.
``paper.yaml:7: waypoints[2].x: expected a number, got 'abc'``; they are raised together as
one ConfigError (exit code 2), whose ``problems`` holds the lines.
"""

from __future__ import annotations

import difflib
import enum
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TypeVar, runtime_checkable

import msgspec
import msgspec.inspect as mi
import yaml

from geoavoid_mav.errors import ConfigError

T = TypeVar("T")

# A field path: mapping keys and sequence indices from the document root, e.g.
# ("waypoints", 2, "x") for ``waypoints[2].x``.
FieldPath = tuple[str | int, ...]

MAX_FILE_BYTES = 1 << 20  # 1 MiB: no configuration file of this project comes near it.
# Nodes constructed per document: far above any real file, far below an alias bomb.
_MAX_NODES = 200_000
_MAX_DEPTH = 64

# libyaml's parser when PyYAML was built with it (100x faster on a 1 MiB file), else PyYAML's
# own; both only compose here, and only the safe constructor ever builds a value.
_SafeLoader: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

_TAG_PREFIX = "tag:yaml.org,2002:"
_CORE_TAGS = {
    _TAG_PREFIX + name for name in ("str", "int", "float", "bool", "null", "seq", "map")
}
# YAML 1.1 reads 1:30 as 90 and 010 as 8; in a flight file that is a trap, not a feature.
_SEXAGESIMAL = re.compile(r"^[-+]?[0-9][0-9_]*(:[0-5]?[0-9])+(\.[0-9_]*)?$")
_OCTAL = re.compile(r"^[-+]?0[0-7_]+$")


class _Rejected:
    """Stands in for a value the parser already reported (bad tag, ambiguous number), so that
    validation goes on to find the other problems without reporting this one twice."""

    def __repr__(self) -> str:
        return "<rejected>"


REJECTED = _Rejected()


@runtime_checkable
class SelfChecking(Protocol):
    """A Struct with checks msgspec's per-field constraints cannot express (cross-field)."""

    def field_problems(self) -> Iterable[tuple[FieldPath, str]]:
        """Each problem as (field path from this Struct, message); empty when all is well."""
        ...


def format_field_path(path: FieldPath) -> str:
    """("waypoints", 2, "x") -> "waypoints[2].x"; the root is the empty string."""
    text = ""
    for part in path:
        if isinstance(part, int):
            text += f"[{part}]"
        else:
            text += f".{part}" if text else str(part)
    return text


@dataclass(frozen=True)
class YamlDocument:
    """A parsed YAML document: plain data and where each part of it came from.

    Fields:
        source: the name problems are reported under (the file name as given).
        data: the document as plain Python data (dict / list / str / int / float / bool / None).
        lines: 1-based line of each value, by field path (the root is ``()``).
        key_lines: 1-based line of each mapping key, by the field path the key leads to.
        problems: problem lines the parser already found in values it could read around (a
            forbidden tag, an ambiguous number, a duplicate key); such a value is REJECTED in
            ``data``. ``validate_document`` reports them with the schema's problems.
    """

    source: str
    data: Any
    lines: dict[FieldPath, int]
    key_lines: dict[FieldPath, int]
    problems: tuple[str, ...] = ()

    def line_of(self, path: FieldPath) -> int:
        """Line of a field, or of its nearest ancestor present in the file.

        A mapping entry is placed on its key's line (``waypoints:``, not the first item on the
        line below it); a sequence item on its own line.
        """
        for depth in range(len(path), -1, -1):
            prefix = path[:depth]
            if prefix in self.key_lines:
                return self.key_lines[prefix]
            if prefix in self.lines:
                return self.lines[prefix]
        return 1

    def problem(self, path: FieldPath, message: str) -> str:
        """One problem line: ``source:line: field.path: message``."""
        where = format_field_path(path)
        prefix = f"{self.source}:{self.line_of(path)}: "
        return prefix + (f"{where}: {message}" if where else message)


def raise_problems(source: str, what: str, problems: list[str]) -> None:
    """Raise the ConfigError for ``problems`` (no-op when there are none)."""
    if not problems:
        return
    if len(problems) == 1:
        raise ConfigError(problems[0], problems=(problems[0],))
    raise ConfigError(f"{source}: {len(problems)} problems in the {what}", problems=tuple(problems))


def describe_value(value: Any) -> str:
    """How a value from a file is shown in a message: the value itself, or its kind."""
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + "..."
        return repr(shown)
    if isinstance(value, int | float):
        return f"{value!r}"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return f"a list of {len(value)} item" + ("" if len(value) == 1 else "s")
    return type(value).__name__


# ---------------------------------------------------------------------------------------------
# 1. text -> plain data with line marks


def read_yaml_file(path: str | Path, *, what: str) -> str:
    """Read a YAML file as text: at most MAX_FILE_BYTES, UTF-8, not empty.

    Raises ConfigError naming the file (and for bad UTF-8, the offending byte).
    """
    source = str(path)
    try:
        with open(path, "rb") as handle:
            raw = handle.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(f"{source}: no such {what}") from None
    except IsADirectoryError:
        raise ConfigError(f"{source}: is a directory, expected a {what}") from None
    except OSError as error:
        raise ConfigError(f"{source}: cannot read the {what}: {error.strerror}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError(
            f"{source}: the {what} is larger than {MAX_FILE_BYTES} bytes (1 MiB); "
            "this is not a configuration file"
        )
    return decode_yaml_bytes(raw, source)


def decode_yaml_bytes(raw: bytes, source: str) -> str:
    """UTF-8 (an optional BOM is dropped) -> text; ConfigError naming the first bad byte."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line = raw.count(b"\n", 0, error.start) + 1
        raise ConfigError(
            f"{source}:{line}: byte {error.start} (0x{raw[error.start]:02x}) is not valid "
            "UTF-8; save the file as UTF-8 text"
        ) from None


class _Builder:
    """Turns a composed node tree into plain data, recording lines and collecting problems."""

    def __init__(self, loader: Any, source: str) -> None:
        self.loader = loader
        self.source = source
        self.lines: dict[FieldPath, int] = {}
        self.key_lines: dict[FieldPath, int] = {}
        self.problems: list[str] = []
        self.count = 0
        self.active: set[int] = set()

    def fail(self, node: yaml.Node, path: FieldPath, message: str) -> None:
        where = format_field_path(path)
        line = node.start_mark.line + 1
        self.problems.append(
            f"{self.source}:{line}: " + (f"{where}: {message}" if where else message)
        )

    def build(self, node: yaml.Node, path: FieldPath) -> Any:
        self.count += 1
        if self.count > _MAX_NODES:
            raise ConfigError(
                f"{self.source}:{node.start_mark.line + 1}: more than {_MAX_NODES} YAML nodes "
                "(an alias expanding into itself many times?)"
            )
        if len(path) > _MAX_DEPTH:
            raise ConfigError(
                f"{self.source}:{node.start_mark.line + 1}: nested deeper than {_MAX_DEPTH} levels"
            )
        self.lines[path] = node.start_mark.line + 1
        tag = node.tag
        if tag not in _CORE_TAGS:
            shown = "!!" + tag[len(_TAG_PREFIX) :] if tag.startswith(_TAG_PREFIX) else tag
            if tag == _TAG_PREFIX + "timestamp":
                self.fail(node, path, f"dates are not allowed here, got {node.value!r}")
            else:
                self.fail(node, path, f"YAML tag {shown} is not allowed (plain data only)")
            return REJECTED
        if isinstance(node, yaml.ScalarNode):
            return self.scalar(node, path)
        if id(node) in self.active:
            self.fail(node, path, "a recursive alias (a collection that contains itself)")
            return REJECTED
        self.active.add(id(node))
        try:
            if isinstance(node, yaml.SequenceNode):
                return [self.build(item, (*path, i)) for i, item in enumerate(node.value)]
            return self.mapping(node, path)
        finally:
            self.active.discard(id(node))

    def scalar(self, node: yaml.ScalarNode, path: FieldPath) -> Any:
        if node.tag in (_TAG_PREFIX + "int", _TAG_PREFIX + "float"):
            text = node.value.strip()
            if _SEXAGESIMAL.match(text) or _OCTAL.match(text):
                self.fail(
                    node, path, f"ambiguous number {text!r} (YAML 1.1 reads it as base 60 or 8); "
                    "write a plain decimal number, or quote it for a string"
                )
                return REJECTED
        return self.loader.construct_object(node, deep=True)

    def mapping(self, node: yaml.MappingNode, path: FieldPath) -> dict[str, Any]:
        result: dict[str, Any] = {}
        first_line: dict[str, int] = {}
        for key_node, value_node in node.value:
            if key_node.tag == _TAG_PREFIX + "merge":
                self.fail(key_node, path, "merge keys (<<) are not supported; write the keys out")
                continue
            key = self.build(key_node, (*path, "<key>"))
            self.lines.pop((*path, "<key>"), None)
            if not isinstance(key, str):
                self.fail(key_node, path, f"keys must be names, got {describe_value(key)}")
                continue
            line = key_node.start_mark.line + 1
            if key in result:
                self.fail(
                    key_node, (*path, key), f"duplicate key (first given on line {first_line[key]})"
                )
                continue
            first_line[key] = line
            self.key_lines[(*path, key)] = line
            result[key] = self.build(value_node, (*path, key))
        return result


def parse_yaml_text(text: str, source: str, *, what: str = "file") -> YamlDocument:
    """Parse one YAML document safely into plain data with line marks.

    Raises ConfigError (every problem at once where the syntax allowed parsing) for: a syntax
    error, more than one document, an empty document, a top level that is not a mapping, a
    tag outside the YAML core schema, a duplicate or non-string key, an ambiguous number.
    """
    if not text.strip():
        raise ConfigError(f"{source}: the {what} is empty")
    loader = _SafeLoader(text)
    try:
        try:
            root = loader.get_single_node()
        except yaml.MarkedYAMLError as error:
            mark = error.problem_mark or error.context_mark
            line = mark.line + 1 if mark is not None else 1
            column = f" (column {mark.column + 1})" if mark is not None else ""
            problem = error.problem or "invalid YAML"
            if error.context:
                started = ""
                if error.context_mark is not None and error.context_mark is not mark:
                    started = f" (started on line {error.context_mark.line + 1})"
                # PyYAML splits "expected X" / "but found Y" across context and problem.
                if problem.startswith("but "):
                    problem = f"{error.context}{started}, {problem}"
                else:
                    problem = f"{problem} {error.context}{started}"
            raise ConfigError(f"{source}:{line}: YAML syntax error{column}: {problem}") from None
        except yaml.YAMLError as error:
            raise ConfigError(f"{source}: YAML error: {error}") from None
        except RecursionError:
            raise ConfigError(f"{source}: YAML nested too deeply") from None
        if root is None:
            raise ConfigError(f"{source}: the {what} is empty (only comments)")
        builder = _Builder(loader, source)
        data = builder.build(root, ())
    finally:
        loader.dispose()
    if not isinstance(data, dict):
        raise_problems(source, what, builder.problems)
        raise ConfigError(
            f"{source}:{root.start_mark.line + 1}: expected a mapping of keys at the top "
            f"level, got {describe_value(data)}"
        )
    return YamlDocument(source, data, builder.lines, builder.key_lines, tuple(builder.problems))


# ---------------------------------------------------------------------------------------------
# 2. plain data -> Struct


def _type_name(info: mi.Type) -> str:
    """A schema type in words, for 'expected ...' messages."""
    while isinstance(info, mi.Metadata):
        info = info.type
    if isinstance(info, mi.FloatType):
        return "a number"
    if isinstance(info, mi.IntType):
        return "an integer"
    if isinstance(info, mi.StrType):
        return "a string"
    if isinstance(info, mi.BoolType):
        return "true or false"
    if isinstance(info, mi.NoneType):
        return "nothing (null)"
    if isinstance(info, mi.EnumType):
        return "one of " + ", ".join(str(member.value) for member in info.cls)
    if isinstance(info, mi.LiteralType):
        return "one of " + ", ".join(str(value) for value in info.values)
    if isinstance(info, mi.TupleType):
        return f"a list of {len(info.item_types)} items"
    if isinstance(info, mi.ListType | mi.VarTupleType | mi.SetType | mi.FrozenSetType):
        return "a list"
    if isinstance(info, mi.StructType | mi.DictType | mi.TypedDictType | mi.DataclassType):
        return "a mapping"
    if isinstance(info, mi.UnionType):
        return " or ".join(_type_name(t) for t in info.types)
    return type(info).__name__


def _bounds_problem(info: mi.FloatType | mi.IntType, value: float) -> str | None:
    unit_free = describe_value(value)
    if info.gt is not None and not value > info.gt:
        return f"must be > {info.gt:g}, got {unit_free}"
    if info.ge is not None and not value >= info.ge:
        return f"must be >= {info.ge:g}, got {unit_free}"
    if info.lt is not None and not value < info.lt:
        return f"must be < {info.lt:g}, got {unit_free}"
    if info.le is not None and not value <= info.le:
        return f"must be <= {info.le:g}, got {unit_free}"
    return None


def _length_problem(info: Any, value: Any, noun: str) -> str | None:
    size = len(value)
    if info.min_length is not None and size < info.min_length:
        return f"needs at least {info.min_length} {noun}, got {size}"
    if info.max_length is not None and size > info.max_length:
        return f"allows at most {info.max_length} {noun}, got {size}"
    return None


class _Checker:
    """Walks plain data against msgspec type info, collecting (path, message)."""

    def __init__(self) -> None:
        self.found: list[tuple[FieldPath, str]] = []

    def add(self, path: FieldPath, message: str) -> None:
        self.found.append((path, message))

    def check(self, value: Any, info: mi.Type, path: FieldPath) -> None:
        while isinstance(info, mi.Metadata):  # Meta(description=...) wraps the real type
            info = info.type
        if value is REJECTED or isinstance(info, mi.AnyType | mi.CustomType):
            return
        if isinstance(info, mi.UnionType):
            self.union(value, info, path)
        elif isinstance(info, mi.FloatType):
            if isinstance(value, bool) or not isinstance(value, int | float):
                self.expected(info, value, path)
            elif not math.isfinite(value):
                self.add(path, f"expected a finite number, got {value!r}")
            elif (message := _bounds_problem(info, value)) is not None:
                self.add(path, message)
        elif isinstance(info, mi.IntType):
            if isinstance(value, bool) or not isinstance(value, int):
                self.expected(info, value, path)
            elif (message := _bounds_problem(info, value)) is not None:
                self.add(path, message)
        elif isinstance(info, mi.StrType):
            if not isinstance(value, str):
                self.expected(info, value, path)
            elif (message := _length_problem(info, value, "characters")) is not None:
                self.add(path, message)
            elif info.pattern is not None and re.search(info.pattern, value) is None:
                self.add(path, f"{value!r} does not match the pattern {info.pattern}")
        elif isinstance(info, mi.BoolType):
            if not isinstance(value, bool):
                self.expected(info, value, path)
        elif isinstance(info, mi.NoneType):
            if value is not None:
                self.expected(info, value, path)
        elif isinstance(info, mi.EnumType):
            if value not in {member.value for member in info.cls}:
                self.expected(info, value, path)
        elif isinstance(info, mi.LiteralType):
            if value not in info.values:
                self.expected(info, value, path)
        elif isinstance(info, mi.TupleType):
            if not isinstance(value, list):
                self.expected(info, value, path)
            elif len(value) != len(info.item_types):
                self.add(path, f"expected {_type_name(info)}, got {describe_value(value)}")
            else:
                for i, (item, item_info) in enumerate(zip(value, info.item_types, strict=True)):
                    self.check(item, item_info, (*path, i))
        elif isinstance(info, mi.ListType | mi.VarTupleType | mi.SetType | mi.FrozenSetType):
            if not isinstance(value, list):
                self.expected(info, value, path)
                return
            if (message := _length_problem(info, value, "entries")) is not None:
                self.add(path, message)
            for i, item in enumerate(value):
                self.check(item, info.item_type, (*path, i))
        elif isinstance(info, mi.DictType):
            if not isinstance(value, dict):
                self.expected(info, value, path)
                return
            for key, item in value.items():
                self.check(key, info.key_type, (*path, key))
                self.check(item, info.value_type, (*path, key))
        elif isinstance(info, mi.StructType):
            self.struct(value, info, path)
        # Other types (dates, bytes, ...) are left to msgspec.convert.

    def expected(self, info: mi.Type, value: Any, path: FieldPath) -> None:
        message = f"expected {_type_name(info)}, got {describe_value(value)}"
        if isinstance(info, mi.StrType) and isinstance(value, bool | int | float):
            # YAML 1.1 reads yes/no/on/off as booleans and 1e3 as a string: say how to fix it.
            message += "; quote it to make it a string"
        self.add(path, message)

    def union(self, value: Any, info: mi.UnionType, path: FieldPath) -> None:
        options = info.types
        if value is not None:
            # An optional field that is present is judged as its type alone ("must be > 0").
            options = tuple(t for t in options if not isinstance(t, mi.NoneType))
            if len(options) == 1:
                self.check(value, options[0], path)
                return
        fallback: list[tuple[FieldPath, str]] | None = None
        for option in options:
            trial = _Checker()
            trial.check(value, option, path)
            if not trial.found:
                return
            # Report against the option of the value's own kind (a list against the list type).
            same_kind = (isinstance(value, list) and _is_array(option)) or (
                isinstance(value, dict) and _is_mapping(option)
            )
            if same_kind and fallback is None:
                fallback = trial.found
        if fallback is not None:
            self.found.extend(fallback)
        else:
            self.expected(info, value, path)

    def struct(self, value: Any, info: mi.StructType, path: FieldPath) -> None:
        if not isinstance(value, dict):
            self.expected(info, value, path)
            return
        names = [f.encode_name for f in info.fields]
        if info.forbid_unknown_fields:
            for key in value:
                if key not in names:
                    hint = difflib.get_close_matches(key, names, n=1, cutoff=0.6)
                    message = f"unknown key {key!r}" + (
                        f"; did you mean {hint[0]!r}?" if hint else
                        "; allowed: " + ", ".join(names)
                    )
                    self.add((*path, key), message)
        for f in info.fields:
            if f.encode_name in value:
                self.check(value[f.encode_name], f.type, (*path, f.encode_name))
            elif f.required:
                self.add(
                    (*path, f.encode_name), f"required, but missing (expected {_type_name(f.type)})"
                )


def _is_array(info: mi.Type) -> bool:
    while isinstance(info, mi.Metadata):
        info = info.type
    return isinstance(info, mi.TupleType | mi.ListType | mi.VarTupleType | mi.SetType)


def _is_mapping(info: mi.Type) -> bool:
    while isinstance(info, mi.Metadata):
        info = info.type
    return isinstance(info, mi.StructType | mi.DictType | mi.TypedDictType | mi.DataclassType)


_MSGSPEC_AT = re.compile(r"^(?P<message>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.DOTALL)
_PATH_PART = re.compile(r"\.([^.\[]+)|\[(\d+)\]")


def _translate_msgspec_error(error: msgspec.ValidationError) -> tuple[FieldPath, str]:
    """msgspec's ``Expected `float`, got `str` - at `$.a[2].b` `` -> (("a", 2, "b"), message)."""
    match = _MSGSPEC_AT.match(str(error))
    if match is None:  # the pattern matches any string; kept total for safety
        return (), str(error)
    path: list[str | int] = []
    for name, index in _PATH_PART.findall(match.group("path") or ""):
        path.append(int(index) if index else name)
    message = match.group("message").replace("`", "'")
    return tuple(path), message[:1].lower() + message[1:]


def _line_of_problem(text: str) -> int:
    match = re.match(r"^.*?:(\d+): ", text)
    return int(match.group(1)) if match else 0


def _self_check_problems(obj: Any) -> list[tuple[FieldPath, str]]:
    if isinstance(obj, SelfChecking):
        return list(obj.field_problems())
    return []


def validate_document(document: YamlDocument, struct_type: type[T], *, what: str) -> T:
    """Validate a parsed document against a msgspec Struct and build it.

    Collects every schema problem it can see at once (see ``_Checker``); when there are none,
    converts with ``msgspec.convert`` and runs the Struct's own ``field_problems`` (if it is
    ``SelfChecking``). Raises ConfigError with one ``file:line: field: message`` per problem.
    """
    checker = _Checker()
    checker.check(document.data, mi.type_info(struct_type), ())
    problems = [
        (document.line_of(path), i, document.problem(path, message))
        for i, (path, message) in enumerate(checker.found)
    ]
    problems += [(_line_of_problem(text), -1, text) for text in document.problems]
    raise_problems(document.source, what, [text for _, _, text in sorted(problems)])
    try:
        obj = msgspec.convert(document.data, struct_type)
    except msgspec.ValidationError as error:
        path, message = _translate_msgspec_error(error)
        text = document.problem(path, message)
        raise ConfigError(text, problems=(text,)) from None
    checks = [
        (document.line_of(path), i, document.problem(path, message))
        for i, (path, message) in enumerate(_self_check_problems(obj))
    ]
    raise_problems(document.source, what, [text for _, _, text in sorted(checks)])
    return obj


# ---------------------------------------------------------------------------------------------
# 3. both


def load_yaml_struct_text(
    text: str, struct_type: type[T], source_name: str, *, what: str = "file"
) -> T:
    """Parse and validate YAML text (see ``parse_yaml_text`` and ``validate_document``)."""
    if len(text.encode("utf-8", errors="surrogatepass")) > MAX_FILE_BYTES:
        raise ConfigError(
            f"{source_name}: the {what} is larger than {MAX_FILE_BYTES} bytes (1 MiB)"
        )
    document = parse_yaml_text(text, source_name, what=what)
    return validate_document(document, struct_type, what=what)


def load_yaml_struct(path: str | Path, struct_type: type[T], *, what: str) -> T:
    """Load a YAML file into ``struct_type`` (a msgspec Struct), or raise ConfigError.

    ``what`` names the file in messages ("world file", "vehicle file"). Problems are reported
    as ``<path as given>:<line>: <field path>: <message>``.
    """
    text = read_yaml_file(path, what=what)
    return load_yaml_struct_text(text, struct_type, str(path), what=what)


def enum_values(enum_type: type[enum.Enum]) -> str:
    """'enu | ned | global': an Enum's values for help texts."""
    return " | ".join(str(member.value) for member in enum_type)
