"""The SITL process: builds the parts, then the one outer loop that paces simulated time.

:func:`build_sitl` wires a :class:`sitl.vehicle.SimVehicle`, the world's range sensor, the
protocol servers (parameters, mission, MAVFTP) and one personality into an
:class:`sitl.autopilot.core.Autopilot` over UDP endpoints. :meth:`Sitl.run` is the only place
that reads the wall clock (``time.monotonic``):

- real time (``speedup`` X, default 1): simulated time runs X times the wall clock; when the
  loop falls behind by more than ``MAX_LAG_S`` it stops catching up (re-anchors) instead of
  bursting.
- lockstep: while the companion setpoint stream is active, after sending LOCAL_POSITION_NED
  stamped T the loop waits for a setpoint stamped >= T (or ``lockstep_timeout_s`` of wall time;
  after a timeout it free-runs until a newer setpoint arrives, so a stopped client costs one
  timeout, not one per period). Otherwise it free-runs at ``free_run_speedup`` (20x).
  Before the first message from any peer arrives, the clock stays at 0 and a HEARTBEAT goes
  out every ``PRESTART_HEARTBEAT_S`` (0.1 s) of wall time: the flight starts when its peers
  are there, so the same world, seed and command sequence give the same truth, bit for bit.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.logsetup import PACED, get_logger
from geoavoid_mav.mavlink.messages import AUTOPILOT_COMPONENT_ID, SYSTEM_ID, new_encoder
from geoavoid_mav.mavlink.signing import SignatureVerifier, configure_encoder
from geoavoid_mav.util.rates import steps_per
from sitl.autopilot.clock import SimClock
from sitl.autopilot.core import Autopilot
from sitl.autopilot.endpoints import Endpoint, Router, RxCounters, SitlSigning
from sitl.autopilot.ftp import FtpServer
from sitl.autopilot.handlers import SendFn
from sitl.autopilot.mission_server import MissionServer
from sitl.autopilot.param_server import ParamServer
from sitl.autopilot.personality import PERSONALITIES
from sitl.autopilot.truth import TruthWriter
from sitl.dynamics.wind import WindModel
from sitl.sensors.obstacle import ObstacleSensor
from sitl.vehicle import SimVehicle, VehicleParams
from sitl.world import SimWorld

DEFAULT_OUT_URLS = ("udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540")
CONTROL_RATE_HZ = 200  # the core's step: LOCAL_POSITION_NED every 4th, truth every one
PHYSICS_RATE_HZ = 1000
INNER_CONTROL_RATE_HZ = 500
MAX_LAG_S = 0.25
STOP_POLL_S = 0.1  # wall: the longest a lockstep wait goes without looking at stop()
#: wall: the HEARTBEAT period of a lockstep SITL before any peer has spoken. A udpin peer
#: (``geoavoid serve``) learns the SITL's address from its first datagram, so one that binds
#: just after a heartbeat would wait out the period (0.5 s on average at 1 s); these few
#: datagrams stop at the first one received.
PRESTART_HEARTBEAT_S = 0.1
RX_STATUS_PERIOD_S = 1.0  # wall: NAMED_VALUE_INT "RX_BAD" (dropped datagrams, all reasons)
RX_LOG_PERIOD_S = 5.0  # wall: the log line of the drop counters, when they changed
#: the SITL's logger: ``geoavoid sitl: ...`` lines (the CLI configures the one handler)
_log = get_logger("sitl")


@dataclass(frozen=True)
class SitlOptions:
    """Everything ``geoavoid sitl`` takes (validated values)."""

    world: SimWorld
    vehicle: VehicleParams
    autopilot: str = "ardupilot"
    out_urls: tuple[str, ...] = DEFAULT_OUT_URLS
    lockstep: bool = False
    speedup: float = 1.0
    truth_path: Path | None = None
    control_rate_hz: int = CONTROL_RATE_HZ
    lockstep_timeout_s: float = 0.2
    free_run_speedup: float = 20.0
    signing: SitlSigning | None = None
    #: One datagram per endpoint per poll (see :meth:`Sitl.poll`) instead of one per message.
    batch_datagrams: bool = True
    #: Lockstep with a one-period pipeline (docs/sitl.md): after sending LOCAL_POSITION_NED
    #: stamped T the SITL waits for the answer to the previous one (T - 20 ms), applies it from
    #: T on, and simulates T -> T + 20 ms while the companion computes its answer to T.
    lockstep_pipeline: bool = False


class UdpTransport:
    """The core's :class:`sitl.autopilot.core.Transport` over the router's endpoints."""

    def __init__(self, router: Router, signing: SitlSigning | None = None) -> None:
        self.router = router
        self.encoder = new_encoder(SYSTEM_ID, AUTOPILOT_COMPONENT_ID)
        if signing is not None:
            configure_encoder(self.encoder, signing.secret_key, signing.link_id)
        self.sent = 0

    def send(self, msg: mavlink.MAVLink_message) -> None:
        data = msg.pack(self.encoder)
        for e in self.router.endpoints:
            e.send(data)
        self.sent += 1

    def reply_to(self, link: int) -> SendFn:
        endpoint = self.router.endpoints[link]

        def reply(msg: mavlink.MAVLink_message) -> None:
            endpoint.send(msg.pack(self.encoder))
            self.sent += 1

        return reply


def wind_model(world: SimWorld) -> WindModel:
    """World wind (speed, compass direction it blows FROM) -> the air's ENU velocity."""
    to_rad = math.radians(world.wind.from_deg + 180.0)  # the direction the air moves to
    speed = world.wind.speed_mps
    return WindModel(
        mean_east_mps=speed * math.sin(to_rad),
        mean_north_mps=speed * math.cos(to_rad),
        gust_std_mps=world.wind.gust_mps,
    )


class Sitl:
    """A built SITL: the autopilot, its endpoints and the outer loop."""

    def __init__(self, options: SitlOptions) -> None:
        if options.autopilot not in PERSONALITIES:
            raise ConfigError(
                f"--autopilot {options.autopilot!r}: expected one of {sorted(PERSONALITIES)}"
            )
        if not (math.isfinite(options.speedup) and 0.0 < options.speedup <= 1000.0):
            raise ConfigError(f"--speedup {options.speedup!r}: expected a number in (0, 1000]")
        self.options = options
        world = options.world
        personality = PERSONALITIES[options.autopilot]()
        clock = SimClock.at_rate(options.control_rate_hz)
        steps_per("physics rate", PHYSICS_RATE_HZ, "control_rate_hz", options.control_rate_hz)
        vehicle = SimVehicle(
            options.vehicle, (world.start_x_m, world.start_y_m), world.start_psi_rad,
            physics_rate_hz=PHYSICS_RATE_HZ, control_rate_hz=INNER_CONTROL_RATE_HZ,
            wind=wind_model(world), seed=world.seed,
        )
        self.rx = RxCounters()
        signing = options.signing
        verifier = SignatureVerifier(signing.secret_key) if signing is not None else None
        endpoints = [
            Endpoint.open(i, url, signing=signing, verifier=verifier, rx=self.rx,
                          batch=options.batch_datagrams)
            for i, url in enumerate(options.out_urls)
        ]
        self.router = Router(endpoints)
        self.transport = UdpTransport(self.router, signing)
        params = ParamServer(bytewise_encoding=personality.bytewise_param_encoding)
        self.mission = MissionServer(home_item=personality.mission_home_item,
                                     px4_items=personality.name == "px4")
        # ArduPilot reports home as mission item 0; the world's home is the vehicle's home.
        self.mission.set_home(
            round(world.home_lat_deg * 1e7), round(world.home_lon_deg * 1e7), world.home_alt_m
        )
        truth = None
        if options.truth_path is not None:
            truth = TruthWriter(options.truth_path, self._truth_meta(), [o.id for o in
                                                                         world.obstacles])
        self.truth = truth
        self.autopilot = Autopilot(
            personality, vehicle, world, clock, self.transport,
            params=params,
            handlers=(params, self.mission, FtpServer()),
            mission=self.mission,
            range_sensor=ObstacleSensor(world, np.random.default_rng(world.seed)),
            truth=truth,
            capability_flags=params.capability_flag,
            max_motor_rad_s=options.vehicle.airframe.motor_max_rad_s,
            shaping=options.vehicle.control.autopilot_shaping,
        )
        self.received = 0
        self._previous_lpn_ms: int | None = None  # the pipeline's wait: the LPN before the last
        self._waited = False  # the last LOCAL_POSITION_NED waited for an answer (lockstep)
        self._held: list[tuple[Endpoint, mavlink.MAVLink_message]] = []
        self._stop = False
        self._rx_status_wall_s = -math.inf
        self._rx_log_wall_s = -math.inf
        self._rx_logged = ""

    def _truth_meta(self) -> dict[str, object]:
        w = self.options.world
        return {
            "autopilot": self.options.autopilot,
            "control_rate_hz": self.options.control_rate_hz,
            "frame": "enu",
            "home": {"lat": w.home_lat_deg, "lon": w.home_lon_deg, "alt_m": w.home_alt_m},
            "obstacles": [
                {"id": o.id, "radius_m": o.radius_m, "x_m": o.x_m, "y_m": o.y_m,
                 "vx_mps": o.vx_mps, "vy_mps": o.vy_mps}
                for o in w.obstacles
            ],
            "vehicle_radius_m": self.options.vehicle.airframe.radius_m,
        }

    # --- input ---------------------------------------------------------------------------

    def poll(self, timeout_s: float, *, hold_after_ms: int | None = None) -> int:
        """Wait up to ``timeout_s`` (wall) for datagrams; route and handle them. Count them.

        With ``hold_after_ms``, handling stops once a lockstep answer stamped >= that has been
        handled: what follows it is held, unhandled, for the next poll. What the companion sent
        after its answer (a reply to something sent during the wait) then lands at the next
        LOCAL_POSITION_NED, whatever the wall clock did in between.
        """
        # Batched sends leave here, before the wait and after the handling: what the steps
        # since the last poll emitted (in lockstep: the whole period up to LOCAL_POSITION_NED)
        # goes as one datagram per endpoint, replies and forwards at once.
        self.router.flush()
        batch, self._held = self._held, []
        for endpoint in self.router.wait_readable(0.0 if batch else timeout_s):
            batch += [(endpoint, msg) for msg in endpoint.receive()]
        count = 0
        ap = self.autopilot
        for i, (endpoint, msg) in enumerate(batch):
            if hold_after_ms is not None and ap.lockstep_stamp_ms >= hold_after_ms:
                self._held = batch[i:]
                break
            count += 1
            if self.router.route(endpoint, msg):
                ap.handle(msg, endpoint.index)
        self.received += count
        self.router.flush()
        return count

    def stop(self) -> None:
        self._stop = True

    def report_rx(self, now_wall_s: float) -> None:
        """The drop counters (hostile input, issue 6): NAMED_VALUE_INT ``RX_BAD`` once a wall
        second, and a log line every RX_LOG_PERIOD_S when they changed."""
        if now_wall_s - self._rx_status_wall_s >= RX_STATUS_PERIOD_S:
            self._rx_status_wall_s = now_wall_s
            t_ms = int(self.autopilot.t_s * 1000.0) & 0xFFFFFFFF
            total = min(self.rx.total, 2**31 - 1)
            self.transport.send(mavlink.MAVLink_named_value_int_message(t_ms, b"RX_BAD", total))
        if now_wall_s - self._rx_log_wall_s >= RX_LOG_PERIOD_S:
            self._rx_log_wall_s = now_wall_s
            line = self.rx.line()
            if line != self._rx_logged:
                self._rx_logged = line
                # WARNING once anything was dropped (hostile or broken input); paced here already
                level = logging.WARNING if self.rx.total else logging.INFO
                _log.log(level, "rx dropped %s", line, extra={PACED: True})

    # --- the outer loop --------------------------------------------------------------------

    def run(self, *, until_s: float | None = None,
            should_stop: Callable[[], bool] | None = None) -> None:
        """Run until :meth:`stop`, ``should_stop()`` or simulated time ``until_s``."""
        ap = self.autopilot
        opts = self.options
        speedup = opts.free_run_speedup if opts.lockstep else opts.speedup

        def stopping() -> bool:
            return self._stop or (should_stop is not None and should_stop()) or (
                until_s is not None and ap.t_s >= until_s - 1e-9)

        if opts.lockstep:
            while not stopping() and self.received == 0:
                ap.transport.send(ap.heartbeat())
                deadline = time.monotonic() + PRESTART_HEARTBEAT_S
                while not stopping() and self.received == 0 and time.monotonic() < deadline:
                    self.poll(min(0.05, deadline - time.monotonic()))
        ap.start()
        anchor_wall = time.monotonic()
        anchor_sim = ap.t_s
        while not stopping():
            wait_stamp = ap.lockstep_wait_stamp_ms() if opts.lockstep else None
            if opts.lockstep and ap.position_sent_now():
                self._waited = wait_stamp is not None
            if opts.lockstep and opts.lockstep_pipeline:
                if wait_stamp is not None:
                    wait_stamp = self._pipeline_wait(wait_stamp)
                elif ap.position_sent_now():
                    self._previous_lpn_ms = None  # nothing waits here: the pipeline is empty
            if wait_stamp is not None:
                deadline = time.monotonic() + opts.lockstep_timeout_s
                self.poll(0.0, hold_after_ms=wait_stamp)
                while ap.lockstep_stamp_ms < wait_stamp and not stopping():
                    left = deadline - time.monotonic()
                    if left <= 0.0:
                        ap.lockstep_timed_out()
                        self._previous_lpn_ms = None
                        self._waited = False
                        break
                    # In slices: a signal's stop() interrupts select() only for it to be
                    # retried with the time left (PEP 475), so a SIGTERM while the companion
                    # is gone would wait out the whole lockstep timeout.
                    self.poll(min(left, STOP_POLL_S), hold_after_ms=wait_stamp)
                anchor_wall, anchor_sim = time.monotonic(), ap.t_s
            elif opts.lockstep and (ap.lockstep_engaged() or self._previous_lpn_ms is not None):
                # Between two LOCAL_POSITION_NED the companion has nothing to answer: no
                # reading (what arrives is handled at the next wait), no pacing. In the
                # pipeline any client's answer arrives in between: it waits there too.
                anchor_wall, anchor_sim = time.monotonic(), ap.t_s
            elif opts.lockstep and self._waited:
                # A setpoint client (not the companion) paces the clock at each position: in
                # between, read what came (its commands) without pacing at free_run_speedup.
                self.poll(0.0)
                anchor_wall, anchor_sim = time.monotonic(), ap.t_s
            else:
                target = anchor_wall + (ap.t_s - anchor_sim) / speedup
                now = time.monotonic()
                if now < target:
                    self.poll(target - now)
                else:
                    self.poll(0.0)
                    if now - target > MAX_LAG_S:
                        anchor_wall, anchor_sim = now, ap.t_s
            if stopping():
                break
            self.report_rx(time.monotonic())
            ap.step()

    def _pipeline_wait(self, lpn_ms: int) -> int:
        """The pipelined lockstep's wait at LOCAL_POSITION_NED stamped ``lpn_ms``: the answer
        to the LOCAL_POSITION_NED before it (what the companion computed while the SITL
        simulated the last period).

        The new LOCAL_POSITION_NED leaves first (the poll flushes), so the companion works on
        it while the SITL steps; what it sends in answer is handled at the next
        LOCAL_POSITION_NED, one period later, whatever the wall clock did."""
        previous, self._previous_lpn_ms = self._previous_lpn_ms, lpn_ms
        # The first wait (and the first after a timeout) is a plain one, for its own answer:
        # there is no answer in flight to apply yet.
        return lpn_ms if previous is None else previous

    def close(self) -> None:
        # The closing counters: tests and operators read these two lines (INFO, once a run).
        _log.info("rx dropped %s", self.rx.line())
        _log.info("setpoints refused=%d saturated=%d", self.autopilot.refused_setpoints,
                  self.autopilot.saturated_setpoints)
        if self.truth is not None:
            self.truth.close()
        self.router.close()


def build_sitl(options: SitlOptions) -> Sitl:
    return Sitl(options)


__all__ = ["DEFAULT_OUT_URLS", "Sitl", "SitlOptions", "build_sitl"]
