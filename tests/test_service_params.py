"""Component 191's parameter protocol, through real pymavlink encoding and decoding."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.service.params import PARAM_SPECS, ParamStore


def wire(msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
    """Encode as a ground tool would and decode as the service does."""
    sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    receiver = mavlink.MAVLink(None)
    data = msg.pack(sender)
    decoded = receiver.parse_buffer(data)
    assert decoded is not None
    assert len(decoded) == 1
    return decoded[0]


def answer(store: ParamStore, msg: mavlink.MAVLink_message) -> tuple[list, str]:
    replies, reason = store.handle(wire(msg))
    return [wire(r) for r in replies], reason


def test_list_returns_every_parameter_with_index_and_count() -> None:
    store = ParamStore()
    replies, reason = answer(store, mavlink.MAVLink_param_request_list_message(1, 191))
    assert reason == ""
    assert [r.param_id for r in replies] == [s.name for s in PARAM_SPECS]
    assert [r.param_index for r in replies] == list(range(len(PARAM_SPECS)))
    assert {r.param_count for r in replies} == {len(PARAM_SPECS)}
    assert {r.param_type for r in replies} == {mavlink.MAV_PARAM_TYPE_REAL32}
    k1 = next(r for r in replies if r.param_id == "GA_K1")
    assert k1.param_value == pytest.approx(0.8)


def test_read_by_name_and_index() -> None:
    store = ParamStore({"k_avoid": 12.5})
    replies, _ = answer(
        store, mavlink.MAVLink_param_request_read_message(1, 191, b"GA_K_AVOID", -1)
    )
    assert [(r.param_id, r.param_value) for r in replies] == [("GA_K_AVOID", 12.5)]
    replies, _ = answer(store, mavlink.MAVLink_param_request_read_message(1, 191, b"", 1))
    assert replies[0].param_id == "GA_K2"
    replies, reason = answer(store, mavlink.MAVLink_param_request_read_message(1, 191, b"NOPE", -1))
    assert replies == []
    assert "NOPE" in reason


def test_set_accepts_in_range_and_reports_new_value() -> None:
    store = ParamStore()
    store.changed = False
    msg = mavlink.MAVLink_param_set_message(1, 191, b"GA_K3", 2.8, mavlink.MAV_PARAM_TYPE_REAL32)
    replies, reason = answer(store, msg)
    assert reason == ""
    assert replies[0].param_value == pytest.approx(2.8)
    assert store.value("GA_K3") == pytest.approx(2.8)
    assert store.guidance_fields()["k3"] == pytest.approx(2.8)
    assert store.changed
    assert (store.sets_accepted, store.sets_refused) == (1, 0)


@pytest.mark.parametrize(
    ("value", "ptype", "needle"),
    [
        (-1.0, mavlink.MAV_PARAM_TYPE_REAL32, "outside [0.01, 20]"),
        (math.nan, mavlink.MAV_PARAM_TYPE_REAL32, "finite"),
        (math.inf, mavlink.MAV_PARAM_TYPE_REAL32, "finite"),
        (1.0, mavlink.MAV_PARAM_TYPE_INT32, "param_type 6"),
    ],
)
def test_set_refused_keeps_old_value(value: float, ptype: int, needle: str) -> None:
    store = ParamStore()
    msg = mavlink.MAVLink_param_set_message(1, 191, b"GA_K1", value, ptype)
    replies, reason = answer(store, msg)
    assert needle in reason
    assert "GA_K1" in reason
    assert replies[0].param_value == pytest.approx(0.8)
    assert store.value("GA_K1") == pytest.approx(0.8)
    assert store.sets_refused == 1


def test_config_overrides_are_validated_with_field_names() -> None:
    with pytest.raises(ConfigError) as info:
        ParamStore({"k1": 0.0, "k9": 1.0})
    assert info.value.problems == (
        "k1: 0 1/s outside [0.01, 20] (tracking gain k1 (Eq. 8))",
        "k9: not a service parameter",
    )


def test_names_fit_param_id() -> None:
    assert all(len(s.name) <= 16 for s in PARAM_SPECS)
    assert len({s.name for s in PARAM_SPECS}) == len(PARAM_SPECS)
    assert all(s.min_value <= s.default <= s.max_value for s in PARAM_SPECS)


def test_guidance_rules_default_to_the_core_and_reach_it() -> None:
    from geoavoid_mav.guidance import GuidanceParams  # noqa: PLC0415
    from geoavoid_mav.service.app import build_service  # noqa: PLC0415
    from geoavoid_mav.service.config import ServiceConfig  # noqa: PLC0415
    from geoavoid_mav.service.params import GUIDANCE_FIELDS  # noqa: PLC0415

    core = GuidanceParams.defaults()
    rules = ("no_progress_s", "progress_step_m", "approach_after_s", "avoid_exit_hysteresis_m",
             "avoid_exit_angle_rad", "avoid_min_speed_mps", "d_active_clear_m",
             "escape_speed_mps", "escape_near_m", "escape_exit_m", "merge_gap_m",
             "barrier_rate_per_s")
    by_field = {s.field: s for s in PARAM_SPECS}
    for field in rules:
        assert field in GUIDANCE_FIELDS
        assert by_field[field].default == getattr(core, field), field
    # A PARAM_SET of a rule reaches the guidance core; GA_LEAD_T is also the barrier's tau.
    service = build_service(ServiceConfig(), url="udpin:127.0.0.1:0")
    try:
        for name, value in (("GA_NOPROG_T", 7.5), ("GA_BARR_RATE", 1.25), ("GA_LEAD_T", 0.4),
                            ("GA_ESC_EXIT", 0.25)):
            set_msg = mavlink.MAVLink_param_set_message(
                1, 191, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
            service.handle(set_msg, 0.0)
        gparams = service.flight.tuning.guidance  # what the core is handed
        assert gparams is not None
        assert gparams.no_progress_s == pytest.approx(7.5)
        assert gparams.barrier_rate_per_s == pytest.approx(1.25)
        assert gparams.barrier_lag_s == pytest.approx(0.4)
        assert gparams.escape_exit_m == pytest.approx(0.25)
    finally:
        service.link.close()
