"""Guidance parameters: the paper's gains and radii plus the answers to what the paper leaves open
(docs/guidance.md).

Two constructors:

- :meth:`GuidanceParams.paper` reproduces the paper's kinematic setting (Tables 1-2: R_safe =
  R_mc, unbounded reference lead, |omega| <= 5 rad/s as in the reference study; only
  overlapping risk circles are merged).
- :meth:`GuidanceParams.defaults` is the service default: R_safe = R_mc + 0.2 m, bounded lead,
  |omega| <= 3 rad/s (the usual multicopter yaw-rate limit, about 170 deg/s).

Every field is validated on construction; a bad value raises ConfigError naming the field.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from geoavoid_mav.errors import ConfigError

# Fixed iteration counts of the guidance step, the same in its scalar and batch paths.
MERGE_PASSES = 4  # enough for the clusters a 5 m sensor sees; each pass encloses one more
ESCAPE_PASSES = 2  # projections of the escape direction off neighbouring circles
BARRIER_PASSES = 2  # turns of the safety layer's lead out of the circle it violates most


@dataclass(frozen=True)
class GuidanceParams:
    """Scalar parameters of the guidance core (paper frame: ENU, SI units).

    Attributes:
        k1: Eq. (8) gain on the along-heading error e1 [1/s], > 0.
        k2: Eq. (8) gain dividing e2 and sin e3 [m], > 0.
        k3: Eq. (8) gain on sin e3 [m/s], > 0.
        k_avoid: Eq. (30) gain k of the avoidance law [m/s], > 0.
        d_active_m: D_active of Eq. (23) [m], 0 < D_active <= D_detect.
        d_detect_m: D_detect of Eq. (9) [m]; obstacles farther are not sensed.
        r_mc_m: R_mc, vehicle radius including propellers (Table 1) [m].
        r_safe_margin_m: R_safe - R_mc >= 0 (Eq. 13) [m]; 0 is the paper, so R = R_mc + R_ob.
        v_ref_mps: v_r, reference speed along the path (Eq. 6) [m/s].
        v_max_mps: saturation of every commanded speed [m/s].
        omega_max_rad_s: saturation of every commanded heading rate [rad/s].
        k_pos_per_s: K_Pos of the final-approach P controller (Eq. 31) [1/s].
        final_approach_m: distance to T below which Eq. (31) flies [m].
        arrive_tol_m: distance to T below which the vehicle is ARRIVED and stops [m].
        lead_max_m: largest along-path lead of the reference over the vehicle [m]; inf = paper.
        lead_ramp_m: the reference slows linearly over this much lead below lead_max_m [m].
        lead_min_rate: the reference never slows below this fraction of v_r, so a vehicle
            whose reference lies abeam (e1 = 0) while it rides a tangent is never left with
            v_m = 0 (a measured deadlock of a hard lead bound) [-], in (0, 1].
        avoid_exit_angle_rad: hysteresis on Definition 5: an episode ends once |alpha| >
            pi/2 + this (the obstacle is this far behind abeam) [rad]; inf: never by angle.
        avoid_exit_hysteresis_m: an episode also ends once ||D_t|| > D_active + this [m].
        escape_speed_mps: speed straight away from the centre when inside the risk circle [m/s].
        merge_gap_m: the governing obstacle is merged with every sensed risk circle closer to
            it than this (overlapping ones always), and the enclosing circle is avoided: the
            vehicle goes around a cluster instead of threading a gap (docs/guidance.md) [m].
        escape_near_m: ESCAPE flies away from every sensed risk circle closer than this (the
            one it is in included), each outward direction weighted by escape_near_m -
            clearance, so escaping one circle does not push it into a neighbour [m].
        escape_exit_m: once in ESCAPE, the vehicle escapes until its clearance exceeds this,
            so the avoidance law of Eq. (30) restarts with sqrt(D^2 - R^2) > 0 (re-entry) [m].
        d_active_clear_m: avoidance (Eq. 23) is also active within this clearance ||D_t|| - R
            of a risk circle, so a large obstacle (R near D_active) still leaves room to turn:
            the effective D_active is max(D_active, R + this) [m], >= 0; 0 is the paper.
        avoid_min_speed_mps: v_m in AVOID is at least this: Eq. (8) gives v_m = 0 once the
            reference lies behind the tangent heading (e1 < 0), and Eq. (30) then gives
            omega = 0 too -- a measured deadlock; riding the tangent is safe at any speed
            (Theorem 2) [m/s], >= 0, <= v_max.
        progress_step_m: the vehicle makes progress when its distance still to go (reference
            length left + distance to the reference point) falls this much below its least so
            far [m], > 0.
        approach_after_s: once the reference has ended, or after this long without progress,
            the final approach (Eq. 31) flies whatever the distance to T, if the straight
            segment to T is clear of every sensed risk circle (the post-detour stall) [s].
        no_progress_s: after this long without progress the vehicle stops: BLOCKED,
            StopReason.NO_PROGRESS (deadlock, circling in a gap too narrow) [s]; inf: never.
        barrier_rate_per_s: the safety layer applied last to every mode's command (the
            answer to re-entry): the commanded speed toward each sensed risk circle is cut
            so that h2 = (||D_t|| - R) - barrier_lag_s c decays no faster than this rate
            (laws.barrier_approach_limit) [1/s], >= 0; 0 disables it (paper()).
        barrier_lag_s: tau, the autopilot velocity loop's lag the safety layer allows for; the
            service leads its velocity command by omega tau with the same tau (GA_LEAD_T), and
            the layer evaluates the command in that led direction [s], >= 0.
    """

    k1: float = 0.8
    k2: float = 1.2
    k3: float = 1.8
    k_avoid: float = 10.0
    d_active_m: float = 3.0
    d_detect_m: float = 5.0
    r_mc_m: float = 0.35
    r_safe_margin_m: float = 0.2
    v_ref_mps: float = 2.0
    v_max_mps: float = 4.0
    omega_max_rad_s: float = 3.0
    k_pos_per_s: float = 1.0
    final_approach_m: float = 2.0
    arrive_tol_m: float = 0.02
    lead_max_m: float = 2.0
    lead_ramp_m: float = 0.5
    lead_min_rate: float = 0.25
    avoid_exit_angle_rad: float = 0.3
    avoid_exit_hysteresis_m: float = 0.5
    escape_speed_mps: float = 1.0
    merge_gap_m: float = 0.3
    escape_near_m: float = 0.3
    escape_exit_m: float = 0.1
    avoid_min_speed_mps: float = 0.5
    d_active_clear_m: float = 1.5
    progress_step_m: float = 0.5
    approach_after_s: float = 3.0
    no_progress_s: float = 15.0
    barrier_rate_per_s: float = 2.0
    barrier_lag_s: float = 0.3

    def __post_init__(self) -> None:
        problems: list[str] = []
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                problems.append(f"{field.name}: expected a number, got {value!r}")
            elif math.isnan(value):
                problems.append(f"{field.name}: must not be NaN")
        if problems:
            raise ConfigError(f"guidance parameters: {problems[0]}", tuple(problems))
        positive = (
            "k1", "k2", "k3", "k_avoid", "d_active_m", "d_detect_m", "v_ref_mps", "v_max_mps",
            "omega_max_rad_s", "k_pos_per_s", "arrive_tol_m", "lead_max_m", "lead_ramp_m",
            "lead_min_rate",
            "escape_speed_mps", "progress_step_m", "approach_after_s", "no_progress_s",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                problems.append(f"{name}: must be > 0, got {getattr(self, name)!r}")
        non_negative = ("r_mc_m", "r_safe_margin_m", "avoid_exit_angle_rad",
                        "avoid_exit_hysteresis_m", "merge_gap_m", "escape_near_m",
                        "escape_exit_m", "avoid_min_speed_mps", "d_active_clear_m",
                        "barrier_rate_per_s", "barrier_lag_s")
        for name in non_negative:
            if not getattr(self, name) >= 0.0:
                problems.append(f"{name}: must be >= 0, got {getattr(self, name)!r}")
        for name in dataclasses.fields(self):
            value = getattr(self, name.name)
            if math.isinf(value) and name.name not in ("lead_max_m", "avoid_exit_angle_rad",
                                                          "approach_after_s", "no_progress_s"):
                problems.append(f"{name.name}: must be finite, got {value!r}")
        if self.d_active_m > self.d_detect_m:
            problems.append(
                f"d_active_m: must be <= d_detect_m ({self.d_detect_m}), got {self.d_active_m}"
            )
        if self.avoid_min_speed_mps > self.v_max_mps:
            problems.append(f"avoid_min_speed_mps: must be <= v_max_mps ({self.v_max_mps}),"
                            f" got {self.avoid_min_speed_mps}")
        if self.lead_min_rate > 1.0:
            problems.append(f"lead_min_rate: must be <= 1, got {self.lead_min_rate!r}")
        if not self.arrive_tol_m < self.final_approach_m:
            problems.append(
                f"arrive_tol_m: must be < final_approach_m ({self.final_approach_m}),"
                f" got {self.arrive_tol_m}"
            )
        if problems:
            raise ConfigError(f"guidance parameters: {problems[0]}", tuple(problems))

    @property
    def r_safe_m(self) -> float:
        """R_safe = R_mc + margin (Eq. 13: R_safe >= R_mc)."""
        return self.r_mc_m + self.r_safe_margin_m

    @classmethod
    def paper(cls, **overrides: Any) -> GuidanceParams:
        """The paper's setting (Tables 1-2): zero margin, unbounded lead, 5 rad/s limit."""
        base: dict[str, Any] = {
            "r_safe_margin_m": 0.0,
            "merge_gap_m": 0.0,
            "escape_near_m": 0.0,
            "escape_exit_m": 0.0,
            "avoid_min_speed_mps": 0.0,
            "d_active_clear_m": 0.0,
            "barrier_rate_per_s": 0.0,
            "lead_max_m": math.inf,
            "omega_max_rad_s": 5.0,
            "v_max_mps": 5.0,
        }
        base.update(overrides)
        return cls(**base)

    @classmethod
    def defaults(cls, **overrides: Any) -> GuidanceParams:
        """The service default (margin 0.2 m, bounded lead); see docs/guidance.md."""
        return cls(**overrides)

    def replace(self, **changes: Any) -> GuidanceParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)
