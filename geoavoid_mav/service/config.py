"""The schema of ``configs/service.yaml`` (read with the project's one YAML loader).

Every field has a unit in its name and a default, so an empty mapping is a valid config; unknown
keys are errors naming the key and line (``geoavoid_mav.files.load_yaml_struct``). The
``guidance`` block gives the defaults of component 191's GA_* parameters by GuidanceParams field
name (see :mod:`geoavoid_mav.service.params` for names, units and ranges); a ground tool may
change them at run time with PARAM_SET.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import msgspec

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.files import load_yaml_struct
from geoavoid_mav.perception import PerceptionConfig
from geoavoid_mav.resources import config_file
from geoavoid_mav.service.params import ParamStore

_PERCEPTION = PerceptionConfig()  # the defaults of the perception section


class SigningSection(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """``signing:`` of the service config: MAVLink 2 signing of the service's link.

    Fields:
        key_file: path of the key file (32 raw bytes or 64 hex characters, mode 0600 or
            stricter; a relative path is taken from the working directory). Read when the
            service starts; never logged.
        link_id: link id stamped on what the service signs (0..255).
        accept_unsigned: also take unsigned messages (default false: refused and counted).
    """

    key_file: str
    link_id: int = 0
    accept_unsigned: bool = False


class PerceptionSection(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """``perception:`` of the service config: the obstacle tracker's settings
    (:class:`geoavoid_mav.perception.PerceptionConfig`; docs/perception.md). The detection
    settings (clustering, centre fit) keep their defaults.

    Fields:
        gate_m: association gate between a detection's and a track's centre (> 0).
        smoothing: weight of a new detection in a track's centre and radius, (0, 1].
        timeout_s: a track unseen this long (autopilot time) is forgotten (> 0).
        coverage_hold_s: how long a reading counts as coverage of its sector (> 0).
        ring_bin_deg: resolution of the coverage ring, 0.1..10 degrees.
        max_obstacles: slots of the guidance's obstacle arrays, 1..64: the tracks nearest to
            the vehicle fill them.
        velocity_gain: beta of the alpha-beta filter on a track's centre, [0, 1] (0 keeps
            every obstacle still).
        max_speed_mps: bound on an obstacle's estimated speed (>= 0).
    """

    gate_m: float = _PERCEPTION.gate_m
    smoothing: float = _PERCEPTION.smoothing
    timeout_s: float = _PERCEPTION.timeout_s
    coverage_hold_s: float = _PERCEPTION.coverage_hold_s
    ring_bin_deg: float = math.degrees(_PERCEPTION.ring_bin_rad)
    max_obstacles: int = _PERCEPTION.max_obstacles
    velocity_gain: float = _PERCEPTION.velocity_gain
    max_speed_mps: float = _PERCEPTION.max_speed_mps

    def to_config(self) -> PerceptionConfig:
        """The tracker's settings (degrees to radians)."""
        return PerceptionConfig(
            gate_m=self.gate_m,
            smoothing=self.smoothing,
            timeout_s=self.timeout_s,
            coverage_hold_s=self.coverage_hold_s,
            ring_bin_rad=math.radians(self.ring_bin_deg),
            max_obstacles=self.max_obstacles,
            velocity_gain=self.velocity_gain,
            max_speed_mps=self.max_speed_mps,
        )


class ServiceConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """``configs/service.yaml``.

    Fields:
        connect: pymavlink URL the service listens on (``udpin:0.0.0.0:14540``).
        target_system / target_component: the autopilot's ids.
        guidance_rate_hz: the guidance and setpoint rate; also the rate the service asks for
            LOCAL_POSITION_NED and ATTITUDE with MAV_CMD_SET_MESSAGE_INTERVAL.
        rate_check_s: autopilot-time seconds after the request when the arriving rates are
            checked; rate_min_fraction: the least fraction of guidance_rate_hz that passes.
        position_timeout_s / attitude_timeout_s: wall-clock age after which LOCAL_POSITION_NED /
            ATTITUDE count as stale (zero velocity, then hold).
        obstacle_timeout_s: age after which obstacle data counts as stale while flying (stop,
            like PX4's CP_GO_NO_DATA = 0).
        heartbeat_timeout_s: wall seconds without any valid message of the autopilot (not
            the HEARTBEAT alone: liveness from traffic) after which the link is lost
            (setpoints stop so the autopilot's own failsafe acts).
        blind_half_width_deg: half-width of the cone around the direction of travel in which
            an unknown sensor sector stops the vehicle.
        takeoff_tolerance_m: take-off counts as done this close below the mission altitude.
        phase_timeout_s: autopilot-time limit of each transitional phase (arming, take-off...).
        command_timeout_s / command_retries: wall-clock retry interval and count of commands
            (10: a round trip lost 36 % of the time at 20 % loss each way fails 11 times
            in a row with 1e-5; docs/reliability.md).
        mission_timeout_s: wall-clock limit of the mission download.
        start_align_ms: a mission start begins at the first LOCAL_POSITION_NED at or after the
            next whole multiple of this (autopilot time_boot_ms) after the request, so every
            SITL schedule meets the flight at the same phase each run; costs at most this long
            before arming on a vehicle. 0 (the default): begin at the next
            LOCAL_POSITION_NED; ``geoavoid sim --model full`` runs the service with 1000.
        require_obstacle_data: stop when no obstacle data arrives (true); false lets a vehicle
            without a range sensor fly (then nothing is avoided; logged at start).
        guidance: defaults of the GA_* parameters by field name (k1, k2, ..., vz_max_mps).
        rerun: ``spawn``, ``connect`` or ``save:FILE``; empty for no visualisation.
        signing: MAVLink 2 signing (:class:`SigningSection`); absent: off.
        perception: the obstacle tracker's settings (:class:`PerceptionSection`).
        lockstep_answer: answer every LOCAL_POSITION_NED (GA_PHASE while no setpoint
            streams), as a lockstep simulator needs (docs/sitl.md); false on a vehicle: GA_PHASE
            then goes at GA_TLM_HZ and on a change only, inside the telemetry budget.
        log_dir: directory of the flight record (``service.tlog``, :mod:`geoavoid_mav.tlog`);
            empty: none. ``--log-dir`` overrides it; the unit uses ``/var/log/geoavoid``.
        log_max_bytes / log_backups: size cap of one .tlog and how many rotated ones are kept.
        state_dir: directory where GA_* parameters set at run time are persisted
            (``params.json``, written atomically; see :mod:`geoavoid_mav.state`) and read back
            at start; empty (the default): nothing is persisted. The deployment uses
            ``/var/lib/geoavoid`` (systemd's StateDirectory).
    """

    connect: str = "udpin:0.0.0.0:14540"
    target_system: int = 1
    target_component: int = 1
    guidance_rate_hz: float = 50.0
    rate_check_s: float = 2.0
    rate_min_fraction: float = 0.7
    position_timeout_s: float = 0.5
    attitude_timeout_s: float = 0.5
    obstacle_timeout_s: float = 1.0
    heartbeat_timeout_s: float = 2.5
    blind_half_width_deg: float = 20.0
    takeoff_tolerance_m: float = 0.3
    phase_timeout_s: float = 60.0
    command_timeout_s: float = 0.5
    command_retries: int = 10
    mission_timeout_s: float = 10.0
    start_align_ms: int = 0
    require_obstacle_data: bool = True
    guidance: dict[str, float] = msgspec.field(default_factory=dict)
    rerun: str = ""
    signing: SigningSection | None = None
    perception: PerceptionSection = msgspec.field(default_factory=PerceptionSection)
    state_dir: str = ""
    lockstep_answer: bool = True
    log_dir: str = ""
    log_max_bytes: int = 64 * 1024 * 1024
    log_backups: int = 4

    def field_problems(self) -> Iterable[tuple[tuple[str, ...], str]]:
        """Range checks msgspec's types cannot express (the loader adds file and line)."""
        return list(_field_problems(self))


_POSITIVE = (
    "guidance_rate_hz",
    "rate_check_s",
    "position_timeout_s",
    "attitude_timeout_s",
    "obstacle_timeout_s",
    "heartbeat_timeout_s",
    "phase_timeout_s",
    "command_timeout_s",
    "mission_timeout_s",
)


def _field_problems(config: ServiceConfig) -> Iterable[tuple[tuple[str, ...], str]]:
    for name in _POSITIVE:
        value = getattr(config, name)
        if not (math.isfinite(value) and value > 0.0):
            yield (name,), f"expected a positive number, got {value!r}"
    if config.guidance_rate_hz > 500.0:
        yield ("guidance_rate_hz",), f"{config.guidance_rate_hz:g} Hz is above 500 Hz"
    if not 0.0 < config.rate_min_fraction <= 1.0:
        yield ("rate_min_fraction",), f"expected (0, 1], got {config.rate_min_fraction!r}"
    if not 0.0 <= config.blind_half_width_deg <= 180.0:
        yield ("blind_half_width_deg",), f"expected [0, 180], got {config.blind_half_width_deg!r}"
    if not 0 <= config.start_align_ms <= 60_000:
        yield ("start_align_ms",), f"expected 0..60000 ms, got {config.start_align_ms}"
    if config.log_max_bytes < 4096:
        yield ("log_max_bytes",), f"expected >= 4096, got {config.log_max_bytes}"
    if not 0 <= config.log_backups <= 100:
        yield ("log_backups",), f"expected 0..100, got {config.log_backups}"
    if config.command_retries < 0:
        yield ("command_retries",), f"expected >= 0, got {config.command_retries}"
    yield from _link_problems(config)
    yield from _perception_problems(config.perception)
    try:
        ParamStore(config.guidance)
    except ConfigError as error:
        for problem in error.problems:
            key, _, message = problem.partition(": ")
            yield ("guidance", key), message


def _link_problems(config: ServiceConfig) -> Iterable[tuple[tuple[str, ...], str]]:
    if not 1 <= config.target_system <= 255:
        yield ("target_system",), f"expected 1..255, got {config.target_system}"
    if not 0 <= config.target_component <= 255:
        yield ("target_component",), f"expected 0..255, got {config.target_component}"
    rerun = config.rerun
    if rerun and rerun not in ("spawn", "connect") and not rerun.startswith("save:"):
        yield ("rerun",), f"expected spawn, connect or save:FILE, got {rerun!r}"
    if config.signing is not None:
        if not 0 <= config.signing.link_id <= 255:
            yield ("signing", "link_id"), f"expected 0..255, got {config.signing.link_id}"
        if not config.signing.key_file.strip():
            yield ("signing", "key_file"), "expected the path of a key file, got ''"


def _perception_problems(section: PerceptionSection) -> Iterable[tuple[tuple[str, ...], str]]:
    def bad(name: str, expected: str) -> tuple[tuple[str, ...], str]:
        return ("perception", name), f"expected {expected}, got {getattr(section, name)!r}"

    for name in ("gate_m", "timeout_s", "coverage_hold_s"):
        if not (math.isfinite(getattr(section, name)) and getattr(section, name) > 0.0):
            yield bad(name, "a positive number")
    if not 0.0 < section.smoothing <= 1.0:
        yield bad("smoothing", "(0, 1]")
    if not 0.1 <= section.ring_bin_deg <= 10.0:
        yield bad("ring_bin_deg", "0.1..10 degrees")
    if not 1 <= section.max_obstacles <= 64:
        yield bad("max_obstacles", "1..64")
    if not 0.0 <= section.velocity_gain <= 1.0:
        yield bad("velocity_gain", "[0, 1]")
    if not (math.isfinite(section.max_speed_mps) and section.max_speed_mps >= 0.0):
        yield bad("max_speed_mps", "a number >= 0")


def check_config(config: ServiceConfig, source: str = "service config") -> ServiceConfig:
    """The range checks, for a config built in code (files are checked while loading)."""
    problems = [
        f"{source}: {'.'.join(path)}: {message}" for path, message in _field_problems(config)
    ]
    if problems:
        raise ConfigError(problems[0], tuple(problems))
    return config


def load_service_config(path: str | Path) -> ServiceConfig:
    """Read and check ``service.yaml`` (errors name the field and line)."""
    return load_yaml_struct(path, ServiceConfig, what="service config")


def default_config_path() -> Path:
    """The packaged ``configs/service.yaml`` (installed wheel or checkout)."""
    return config_file("service.yaml")


#: the system-wide config deploy/install.sh writes
SYSTEM_CONFIG_PATH = Path("/etc/geoavoid/service.yaml")
CONFIG_ENV = "GEOAVOID_CONFIG"


def resolve_config_path(
    cli_path: str | None,
    environ: Mapping[str, str] | None = None,
    system_path: Path = SYSTEM_CONFIG_PATH,
) -> tuple[Path, str]:
    """Which service config to read, and why: ``--config``, then ``$GEOAVOID_CONFIG``, then
    ``/etc/geoavoid/service.yaml`` when it exists, then the packaged default. A path given
    explicitly (flag or variable) must exist: the loader's error names it (exit 2), never a
    silent fall-back to defaults."""
    env = os.environ if environ is None else environ
    if cli_path:
        return Path(cli_path), "--config"
    if env.get(CONFIG_ENV):
        return Path(env[CONFIG_ENV]), f"${CONFIG_ENV}"
    if system_path.is_file():
        return system_path, "system config"
    return default_config_path(), "packaged default"
