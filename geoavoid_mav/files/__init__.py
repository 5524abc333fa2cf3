"""YAML file loaders with schema validation: missions, worlds, and a generic Struct loader.

Every loader reads safe YAML only and reports each problem as
``<file>:<line>: <field path>: <message>`` in one ConfigError (exit code 2).
"""

from geoavoid_mav.files.mission import (
    Frame,
    GuidanceOverrides,
    Mission,
    OnArrival,
    Waypoint,
    dump_mission_yaml,
    load_mission,
    load_mission_text,
)
from geoavoid_mav.files.world import (
    Box,
    Home,
    Obstacle,
    PathMotion,
    Sensor,
    Start,
    Wall,
    Wind,
    World,
    load_world,
    load_world_text,
)
from geoavoid_mav.files.yaml_struct import (
    MAX_FILE_BYTES,
    FieldPath,
    SelfChecking,
    YamlDocument,
    format_field_path,
    load_yaml_struct,
    load_yaml_struct_text,
    parse_yaml_text,
    read_yaml_file,
    validate_document,
)

__all__ = [
    "MAX_FILE_BYTES",
    "Box",
    "FieldPath",
    "Frame",
    "GuidanceOverrides",
    "Home",
    "Mission",
    "Obstacle",
    "OnArrival",
    "PathMotion",
    "SelfChecking",
    "Sensor",
    "Start",
    "Wall",
    "Waypoint",
    "Wind",
    "World",
    "YamlDocument",
    "dump_mission_yaml",
    "format_field_path",
    "load_mission",
    "load_mission_text",
    "load_world",
    "load_world_text",
    "load_yaml_struct",
    "load_yaml_struct_text",
    "parse_yaml_text",
    "read_yaml_file",
    "validate_document",
]
