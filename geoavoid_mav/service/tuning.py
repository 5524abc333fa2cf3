"""The typed values every stage reads, built once whenever a GA_* parameter, the mission or
what the autopilot told about itself changes -- never per setpoint.

:func:`build_tuning` joins the parameter store (GA_*), the mission (v_r, the final approach
radius), the autopilot's velocity-shaping time constant (one tau: the safety layer allows for
the same lag the shaping leads) and its estimate's horizontal accuracy (the arrival
tolerance) into one frozen :class:`Tuning`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from geoavoid_mav.guidance import GuidanceParams
from geoavoid_mav.mavlink.setpoints import SetpointLimits
from geoavoid_mav.service.params import ParamStore, ResponseAllowance
from geoavoid_mav.service.ports import LoadedMission
from geoavoid_mav.shaping import ShapingParams

#: The arrival tolerance follows the autopilot's own horizontal accuracy of its estimate
#: (ESTIMATOR_STATUS.pos_horiz_accuracy, PX4) up to this: judging arrival to GA_ARR_TOL
#: (0.1 m) on an estimate PX4 rates at 0.29 m judged its noise (the estimate jumped 0.3-0.5 m
#: near T and the final approach ended "no progress" short of it). Beyond this the estimate is
#: too poor to call an arrival at all: the tolerance stays here and the vehicle keeps trying.
ARRIVE_TOL_MAX_M = 0.5
#: A change of the accuracy smaller than this does not rebuild the guidance parameters.
ARRIVE_TOL_STEP_M = 0.05


@dataclass(frozen=True, slots=True)
class Tuning:
    """What the stages read of the parameters (see the module docstring).

    guidance: the core's parameters. shaping: the setpoint shaping's. limits: the
    SetpointWriter's saturation. telemetry_period_s: 1 / GA_TLM_HZ. resume_s: GA_RESUME_T.
    arrive_tol_m: GA_ARR_TOL as set (the core's may be widened). offboard_loss_max_s,
    offboard_loss_set: GA_LOSS_T_MAX, GA_LOSS_T_SET (the pre-flight check). response: the
    allowance for the autopilot's shaping. refused: why the core refused the new guidance
    parameters ("" if it did not; then ``guidance`` is the previous).
    """

    guidance: GuidanceParams
    shaping: ShapingParams
    limits: SetpointLimits
    telemetry_period_s: float
    resume_s: float
    arrive_tol_m: float
    offboard_loss_max_s: float
    offboard_loss_set: bool
    response: ResponseAllowance
    refused: str = ""

    def with_accuracy(self, accuracy_m: float) -> Tuning | None:
        """The tuning for a new horizontal accuracy of the autopilot's estimate, or None when
        the arrival tolerance moves by less than ARRIVE_TOL_STEP_M."""
        new_m = arrive_tol_m(self.arrive_tol_m, self.guidance.final_approach_m, accuracy_m)
        if abs(new_m - self.guidance.arrive_tol_m) < ARRIVE_TOL_STEP_M:
            return None
        return replace(self, guidance=replace(self.guidance, arrive_tol_m=new_m))


def arrive_tol_m(base_m: float, final_approach_m: float, accuracy_m: float) -> float:
    """GA_ARR_TOL, or the estimate's horizontal accuracy when the autopilot reports a larger
    one (at most ARRIVE_TOL_MAX_M, and below the final approach radius, as the guidance core
    requires)."""
    if not math.isfinite(accuracy_m) or accuracy_m <= base_m:
        return base_m
    widened_m = min(ARRIVE_TOL_MAX_M, accuracy_m)
    return widened_m if widened_m < final_approach_m else base_m


def build_tuning(
    params: ParamStore,
    mission: LoadedMission | None,
    shaping_tau_s: float,
    accuracy_m: float,
    previous: GuidanceParams | None,
) -> Tuning:
    """The tuning of the current parameters (raises when the core refuses them and there is
    no ``previous`` guidance to keep)."""
    values = params.by_field()
    fields = params.guidance_fields()
    if mission is not None:
        fields["v_ref_mps"] = mission.speed_mps
        if mission.final_approach_m > 0.0:
            # 0 on the vehicle is "GA_FIN_APP": ArduCopter stores no NAV_WAYPOINT param2,
            # so the upload sets the mission's value there instead.
            fields["final_approach_m"] = mission.final_approach_m
    # One tau: the safety layer allows for the same velocity-loop lag the service leads,
    # the autopilot's velocity shaping included (read before the flight).
    response = ResponseAllowance.of(
        shaping_tau_s, mission.speed_mps if mission is not None else 0.0
    )
    if mission is None and math.isfinite(shaping_tau_s):
        # v_r not known yet: the margin waits for the mission (rebuilt at its start).
        response = replace(response, extra_margin_m=0.0)
    lead_s = values["lead_s"] + response.extra_lead_s
    fields["barrier_lag_s"] = lead_s
    fields["arrive_tol_m"] = arrive_tol_m(
        fields["arrive_tol_m"], fields["final_approach_m"], accuracy_m
    )
    refused = ""
    try:
        guidance = GuidanceParams.defaults(**fields)
    except Exception as error:  # a GA_* combination the core refuses (d_active > d_detect)
        if previous is None:
            raise
        guidance, refused = previous, str(error)
    return Tuning(
        guidance=guidance,
        shaping=ShapingParams(
            yaw_kp_per_s=values["yaw_kp_per_s"],
            lead_s=lead_s,
            lag_margin_m=values["lag_margin_m"] + response.extra_margin_m,
            alt_kp_per_s=values["alt_kp_per_s"],
            vz_max_mps=values["vz_max_mps"],
            v_max_mps=values["v_max_mps"],
            omega_max_rad_s=values["omega_max_rad_s"],
        ),
        limits=SetpointLimits(
            v_max_mps=values["v_max_mps"],
            vz_max_mps=values["vz_max_mps"],
            yaw_rate_max_rad_s=values["omega_max_rad_s"],
        ),
        telemetry_period_s=1.0 / values["tlm_hz"],
        resume_s=values["resume_s"],
        arrive_tol_m=values["arrive_tol_m"],
        offboard_loss_max_s=values["offboard_loss_max_s"],
        offboard_loss_set=values["offboard_loss_set"] >= 0.5,
        response=response,
        refused=refused,
    )
