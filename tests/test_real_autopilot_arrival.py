"""The service's arrival tolerance follows the autopilot's own accuracy of its estimate
(PX4's ESTIMATOR_STATUS.pos_horiz_accuracy): a real service on a loopback socket, fed real
pymavlink messages through ``handle``."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.service.app import build_service
from geoavoid_mav.service.config import ServiceConfig
from geoavoid_mav.service.runner import ARRIVE_TOL_MAX_M
from tests.tools.net import free_udp_port

pytestmark = [pytest.mark.integration]


def _estimator_status(pos_horiz_accuracy_m: float) -> mavlink.MAVLink_message:
    """ESTIMATOR_STATUS as PX4 (system 1, component 1) sends it, encoded and parsed back."""
    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = mavlink.MAVLink_estimator_status_message(
        0, 895, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, pos_horiz_accuracy_m, 0.1
    )
    return mavlink.MAVLink(None).parse_char(msg.pack(encoder))


def test_arrival_tolerance_follows_the_estimates_reported_accuracy() -> None:
    """PX4 rates its estimate at ~0.29 m: arrival is judged no tighter than that (GA_ARR_TOL
    0.1 m otherwise), at most ARRIVE_TOL_MAX_M; small changes leave the parameters alone."""
    port = free_udp_port()
    service = build_service(ServiceConfig(), url=f"udpin:127.0.0.1:{port}")
    try:
        service._rebuild_params()
        gparams = service._gparams
        assert gparams is not None
        base_m = service.params.value("GA_ARR_TOL")
        assert gparams.arrive_tol_m == pytest.approx(base_m)
        service.handle(_estimator_status(0.29), 0.0)
        assert service._gparams.arrive_tol_m == pytest.approx(0.29)
        service.handle(_estimator_status(0.31), 0.0)  # under ARRIVE_TOL_STEP_M: kept
        assert service._gparams.arrive_tol_m == pytest.approx(0.29)
        service.handle(_estimator_status(3.0), 0.0)  # too poor: capped
        assert service._gparams.arrive_tol_m == pytest.approx(ARRIVE_TOL_MAX_M)
        service._rebuild_params()  # a rebuild (a mission start) keeps the widened tolerance
        assert service._gparams.arrive_tol_m == pytest.approx(ARRIVE_TOL_MAX_M)
        service.handle(_estimator_status(0.02), 0.0)  # better than GA_ARR_TOL: GA_ARR_TOL
        assert service._gparams.arrive_tol_m == pytest.approx(base_m)
        service.handle(_estimator_status(math.nan), 0.0)
        assert service._gparams.arrive_tol_m == pytest.approx(base_m)
    finally:
        service.link.close()
