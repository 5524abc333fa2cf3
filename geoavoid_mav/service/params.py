"""The service's gains and limits as MAVLink parameters of component 191.

Served with the MAVLink parameter protocol (PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET,
each answered with PARAM_VALUE), so QGroundControl, MAVProxy or ``geoavoid mission upload`` can
set them. Every parameter is a REAL32 with a documented unit and a valid range; a PARAM_SET out
of range, NaN, or of another type is refused: the answer is a PARAM_VALUE with the unchanged
value (what PX4 does, so a ground tool sees the set did not take) and the refusal is counted.

The GA_* gains map onto the guidance core's ``GuidanceParams`` (paper symbols in brackets):
k1, k2, k3 of the tracking law (Eq. 8), k of the avoidance law (Eq. 30), D_active (Eq. 23),
D_detect (Eq. 9), R_mc and the margin R_safe - R_mc (Eq. 12-13), K_pos of Eq. (31), and the
saturation limits the paper leaves implicit; then the guidance's answers to what the paper
leaves open and the campaign's failures an operator would tune (no-progress stop, approach
after a stall, avoidance-exit hysteresis, AVOID speed floor, the D_active clearance of large
obstacles, the escape and merge distances, the safety layer's rate, whose lag tau is ``GA_LEAD_T``:
docs/guidance.md), their defaults those of :meth:`GuidanceParams.defaults`; and the pre-flight
check of the autopilot's offboard-loss timeout (``GA_LOSS_T_MAX``, ``GA_LOSS_T_SET``;
docs/service.md).

The table is the single source of names, ranges and defaults; ``configs/service.yaml`` only
overrides defaults (by the field name in ``field``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.guidance.params import GuidanceParams
from geoavoid_mav.mavlink.messages import param_id_text

PARAM_ID_MAX_LEN = 16  # PARAM_VALUE.param_id is char[16]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: MAVLink name, the config / GuidanceParams field, unit, range, default."""

    name: str
    field: str
    unit: str
    min_value: float
    max_value: float
    default: float
    description: str
    #: the only values accepted, when not empty (a switch: 0 or 1)
    choices: tuple[float, ...] = ()


#: Defaults of the guidance's own rules: the core's service defaults, so the two cannot drift.
_G = GuidanceParams.defaults()

# Guidance gains (fields of GuidanceParams) then service limits (fields of ServiceLimits).
PARAM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("GA_K1", "k1", "1/s", 0.01, 20.0, 0.8, "tracking gain k1 (Eq. 8)"),
    ParamSpec("GA_K2", "k2", "m", 0.01, 20.0, 1.2, "tracking gain k2 (Eq. 8)"),
    ParamSpec("GA_K3", "k3", "m/s", 0.01, 20.0, 1.8, "tracking gain k3 (Eq. 8)"),
    ParamSpec("GA_K_AVOID", "k_avoid", "m/s", 0.01, 100.0, 10.0, "avoidance gain k (Eq. 30)"),
    ParamSpec("GA_D_ACTIVE", "d_active_m", "m", 0.1, 50.0, 3.0, "D_active (Eq. 23)"),
    ParamSpec("GA_D_DETECT", "d_detect_m", "m", 0.1, 100.0, 5.0, "D_detect (Eq. 9)"),
    ParamSpec("GA_R_MC", "r_mc_m", "m", 0.01, 5.0, 0.35, "vehicle radius R_mc (Eq. 13)"),
    ParamSpec("GA_R_SAFE", "r_safe_margin_m", "m", 0.0, 5.0, 0.2, "R_safe - R_mc (Eq. 12-13)"),
    ParamSpec("GA_V_MAX", "v_max_mps", "m/s", 0.1, 20.0, 4.0, "horizontal speed limit"),
    ParamSpec("GA_W_MAX", "omega_max_rad_s", "rad/s", 0.1, 10.0, 3.0, "heading-rate limit"),
    ParamSpec("GA_K_POS", "k_pos_per_s", "1/s", 0.01, 10.0, 1.0, "K_pos (Eq. 31)"),
    ParamSpec("GA_FIN_APP", "final_approach_m", "m", 0.0, 50.0, 2.0, "P control radius (Eq. 31)"),
    ParamSpec("GA_ARR_TOL", "arrive_tol_m", "m", 0.01, 1.0, 0.1, "arrived within this of T"),
    ParamSpec("GA_YAW_KP", "yaw_kp_per_s", "1/s", 0.0, 20.0, 2.0, "nose-to-heading P gain"),
    ParamSpec("GA_LEAD_T", "lead_s", "s", 0.0, 2.0, 0.3, "velocity-loop lag led (tau)"),
    ParamSpec("GA_LAG_MARG", "lag_margin_m", "m", 0.0, 2.0, 0.15, "obstacle growth for loop lag"),
    ParamSpec("GA_ALT_KP", "alt_kp_per_s", "1/s", 0.0, 10.0, 1.0, "altitude hold P gain"),
    ParamSpec("GA_VZ_MAX", "vz_max_mps", "m/s", 0.1, 5.0, 1.0, "vertical speed limit"),
    # The guidance's rules beyond the paper (GuidanceParams; docs/guidance.md).
    ParamSpec("GA_NOPROG_T", "no_progress_s", "s", 1.0, 600.0, _G.no_progress_s,
              "no progress this long: BLOCKED, no progress"),
    ParamSpec("GA_PROG_STEP", "progress_step_m", "m", 0.05, 5.0, _G.progress_step_m,
              "progress = to-go falls by this"),
    ParamSpec("GA_APPR_AFTER", "approach_after_s", "s", 0.1, 60.0, _G.approach_after_s,
              "stalled this long: Eq. 31 approach if clear"),
    ParamSpec("GA_EXIT_HYST", "avoid_exit_hysteresis_m", "m", 0.0, 5.0,
              _G.avoid_exit_hysteresis_m, "AVOID ends beyond D_active + this"),
    ParamSpec("GA_EXIT_ANG", "avoid_exit_angle_rad", "rad", 0.0, 1.5, _G.avoid_exit_angle_rad,
              "AVOID ends once |alpha| > pi/2 + this"),
    ParamSpec("GA_AVOID_VMIN", "avoid_min_speed_mps", "m/s", 0.0, 5.0, _G.avoid_min_speed_mps,
              "least v_m in AVOID (<= GA_V_MAX)"),
    ParamSpec("GA_D_ACT_CLR", "d_active_clear_m", "m", 0.0, 10.0, _G.d_active_clear_m,
              "AVOID also within this of a risk circle"),
    ParamSpec("GA_ESC_SPEED", "escape_speed_mps", "m/s", 0.1, 5.0, _G.escape_speed_mps,
              "ESCAPE speed out of a risk circle"),
    ParamSpec("GA_ESC_NEAR", "escape_near_m", "m", 0.0, 5.0, _G.escape_near_m,
              "ESCAPE away from circles this near"),
    ParamSpec("GA_ESC_EXIT", "escape_exit_m", "m", 0.0, 2.0, _G.escape_exit_m,
              "ESCAPE until clearance > this"),
    ParamSpec("GA_MERGE_GAP", "merge_gap_m", "m", 0.0, 5.0, _G.merge_gap_m,
              "merge risk circles closer than this"),
    # The barrier's lag tau is GA_LEAD_T itself (the service passes lead_s as barrier_lag_s).
    ParamSpec("GA_BARR_RATE", "barrier_rate_per_s", "1/s", 0.0, 20.0, _G.barrier_rate_per_s,
              "safety layer: approach decay rate; 0 off"),
    # Pre-flight (docs/service.md): the autopilot's offboard-loss timeout (PX4 COM_OF_LOSS_T,
    # ArduPilot GUID_TIMEOUT) is how long a dead service's last setpoint is flown.
    ParamSpec("GA_LOSS_T_MAX", "offboard_loss_max_s", "s", 0.1, 5.0, 0.5,
              "largest autopilot offboard-loss timeout"),
    ParamSpec("GA_LOSS_T_SET", "offboard_loss_set", "-", 0.0, 1.0, 1.0,
              "1: set a larger timeout to the bound; 0: refuse", (0.0, 1.0)),
    # Resume after a blip (docs/reliability.md): a flight held for stale link or pose data
    # resumes when fresh data returns within this many seconds (autopilot clock); 0: never.
    ParamSpec("GA_RESUME_T", "resume_s", "s", 0.0, 60.0, 3.0,
              "resume a held flight within this; 0 never"),
    # The telemetry budget (docs/service.md): status to the ground at this rate and on change.
    ParamSpec("GA_TLM_HZ", "tlm_hz", "Hz", 0.1, 10.0, 2.0,
              "NAMED_VALUE_FLOAT status rate to the ground"),
)

GUIDANCE_FIELDS: frozenset[str] = frozenset(
    {
        "k1",
        "k2",
        "k3",
        "k_avoid",
        "d_active_m",
        "d_detect_m",
        "r_mc_m",
        "r_safe_margin_m",
        "v_max_mps",
        "omega_max_rad_s",
        "k_pos_per_s",
        "final_approach_m",
        "arrive_tol_m",
        "no_progress_s",
        "progress_step_m",
        "approach_after_s",
        "avoid_exit_hysteresis_m",
        "avoid_exit_angle_rad",
        "avoid_min_speed_mps",
        "d_active_clear_m",
        "escape_speed_mps",
        "escape_near_m",
        "escape_exit_m",
        "merge_gap_m",
        "barrier_rate_per_s",
    }
)

assert all(len(spec.name) <= PARAM_ID_MAX_LEN for spec in PARAM_SPECS)  # table constant


class ParamStore:
    """The values of component 191's parameters and the protocol that reads and sets them.

    ``handle(msg)`` takes a received PARAM_* message (already known to be addressed to this
    component or broadcast) and returns the PARAM_VALUE messages to send back. Counters:
    ``sets_accepted``, ``sets_refused``.
    """

    def __init__(
        self, overrides: Mapping[str, float] | None = None, specs: Iterable[ParamSpec] = PARAM_SPECS
    ) -> None:
        self._specs: tuple[ParamSpec, ...] = tuple(specs)
        self._by_name = {spec.name: spec for spec in self._specs}
        self._by_field = {spec.field: spec for spec in self._specs}
        self._values: dict[str, float] = {spec.name: spec.default for spec in self._specs}
        self.sets_accepted = 0
        self.sets_refused = 0
        self.changed = True  # read and cleared by the service when it rebuilds its params
        problems: list[str] = []
        for field, value in (overrides or {}).items():
            spec = self._by_field.get(field)
            if spec is None:
                problems.append(f"{field}: not a service parameter")
                continue
            reason = self._check(spec, value)
            if reason:
                problems.append(f"{field}: {reason}")
                continue
            self._values[spec.name] = float(value)
        if problems:
            raise ConfigError(problems[0], tuple(problems))

    @staticmethod
    def _check(spec: ParamSpec, value: float) -> str:
        if not isinstance(value, int | float) or isinstance(value, bool):
            return f"expected a number, got {value!r}"
        if not math.isfinite(value):
            return f"expected a finite number, got {value!r}"
        if not spec.min_value <= value <= spec.max_value:
            return (
                f"{value:g} {spec.unit} outside [{spec.min_value:g}, {spec.max_value:g}] "
                f"({spec.description})"
            )
        if spec.choices and value not in spec.choices:
            allowed = " or ".join(f"{c:g}" for c in spec.choices)
            return f"{value:g} is not {allowed} ({spec.description})"
        return ""

    @property
    def specs(self) -> tuple[ParamSpec, ...]:
        return self._specs

    def value(self, name: str) -> float:
        """Current value of a parameter by MAVLink name (KeyError if unknown)."""
        return self._values[name]

    def by_field(self) -> dict[str, float]:
        """Current values keyed by config / GuidanceParams field name."""
        return {spec.field: self._values[spec.name] for spec in self._specs}

    def guidance_fields(self) -> dict[str, float]:
        """The values that are fields of the guidance core's GuidanceParams."""
        return {f: v for f, v in self.by_field().items() if f in GUIDANCE_FIELDS}

    def set(self, name: str, value: float) -> str:
        """Set one parameter; returns "" if accepted, else the reason it was refused."""
        spec = self._by_name.get(name)
        if spec is None:
            return f"{name}: unknown parameter"
        reason = self._check(spec, value)
        if reason:
            self.sets_refused += 1
            return f"{name}: {reason}"
        self._values[name] = float(value)
        self.sets_accepted += 1
        self.changed = True
        return ""

    def _value_message(self, index: int) -> mavlink.MAVLink_param_value_message:
        spec = self._specs[index]
        return mavlink.MAVLink_param_value_message(
            param_id=spec.name.encode("ascii"),
            param_value=self._values[spec.name],
            param_type=mavlink.MAV_PARAM_TYPE_REAL32,
            param_count=len(self._specs),
            param_index=index,
        )

    def _index(self, name: str) -> int:
        return next(i for i, spec in enumerate(self._specs) if spec.name == name)

    def handle(self, msg: mavlink.MAVLink_message) -> tuple[list[mavlink.MAVLink_message], str]:
        """Answer one PARAM_* message: (messages to send, refusal reason or "")."""
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            return [self._value_message(i) for i in range(len(self._specs))], ""
        if kind == "PARAM_REQUEST_READ":
            index = int(msg.param_index)
            if index >= 0:
                if index >= len(self._specs):
                    return [], f"PARAM_REQUEST_READ: index {index} out of range"
                return [self._value_message(index)], ""
            name = param_id_text(msg.param_id)
            if name not in self._by_name:
                return [], f"PARAM_REQUEST_READ: unknown parameter {name!r}"
            return [self._value_message(self._index(name))], ""
        if kind == "PARAM_SET":
            name = param_id_text(msg.param_id)
            if name not in self._by_name:
                return [], f"PARAM_SET: unknown parameter {name!r}"
            if int(msg.param_type) != mavlink.MAV_PARAM_TYPE_REAL32:
                self.sets_refused += 1
                reason = f"PARAM_SET {name}: param_type {int(msg.param_type)}, expected REAL32 (9)"
            else:
                reason = self.set(name, float(msg.param_value))
            # Always answer with the value now in force, refused or not.
            return [self._value_message(self._index(name))], reason
        return [], ""


#: Lead added per second of the autopilot's velocity-response time constant (ArduCopter
#: accel / jerk, PX4 (1 + D) / P of its velocity loop:
#: :class:`~geoavoid_mav.mavlink.profiles.ResponseParams`). GA_LEAD_T (0.3 s) is the lag of a
#: velocity loop with no shaping (our personalities); real ArduCopter's default shaping of
#: 0.5 s needs about 0.3 s more lead (flown: paper example 1, least centre distance to O1
#: 1.15-1.26 m with GA_LEAD_T alone; 0.8 s of lead over-leads: 1.50 m, a no-progress stop).
RESPONSE_LEAD_PER_TAU = 0.6
#: Lag margin added per metre the vehicle travels in one shaping time constant (v_r tau): the
#: share of that lag by which the real track still sags into the risk circle once led.
#: 0.2 (+0.2 m at 2 m/s) gave 1.45-2.04 m over four flights, 0.35 (+0.35 m) 2.04-2.14 m.
RESPONSE_MARGIN_PER_LAG = 0.35


@dataclass(frozen=True)
class ResponseAllowance:
    """What the service adds for the autopilot's velocity shaping (zero when not known)."""

    shaping_tau_s: float  # NaN: not known
    extra_lead_s: float
    extra_margin_m: float

    @classmethod
    def of(cls, shaping_tau_s: float, v_ref_mps: float) -> ResponseAllowance:
        """The allowance for a shaping time constant (NaN or <= 0: none) at speed v_r."""
        if not math.isfinite(shaping_tau_s) or shaping_tau_s <= 0.0:
            return cls(math.nan, 0.0, 0.0)
        return cls(
            shaping_tau_s,
            RESPONSE_LEAD_PER_TAU * shaping_tau_s,
            RESPONSE_MARGIN_PER_LAG * max(0.0, v_ref_mps) * shaping_tau_s,
        )


NO_ALLOWANCE = ResponseAllowance(math.nan, 0.0, 0.0)
