"""The autopilot core in-process, for the tests that fly it without sockets: the real vehicle,
parameter server and sensors, every message through real MAVLink 2 bytes both ways
(:class:`Wire`), only the sockets left out; :class:`Rig` flies it at 200 Hz."""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink.messages import new_encoder
from sitl.autopilot.clock import SimClock
from sitl.autopilot.core import Autopilot
from sitl.autopilot.param_server import ParamServer
from sitl.autopilot.personality import PERSONALITIES, Phase
from sitl.sensors.obstacle import ObstacleSensor
from sitl.vehicle import DEFAULT_VEHICLE_FILE, SimVehicle, load_vehicle_params
from sitl.world import SimWorld

Msg = mavlink.MAVLink_message
VEHICLE = load_vehicle_params(DEFAULT_VEHICLE_FILE)


class Wire:
    """Both directions through bytes: the ground's encoder -> vehicle parser -> core, and the
    core's encoder (system 1, component 1) -> ground parser -> ``received``."""

    def __init__(self) -> None:
        self.vehicle_encoder = new_encoder(1, 1)
        self.ground_parser = new_encoder(255, 190)
        self.ground_encoder = new_encoder(255, 190)
        self.vehicle_parser = new_encoder(1, 1)
        self.received: list[Msg] = []

    def send(self, msg: Msg) -> None:
        self.received.extend(self.ground_parser.parse_buffer(msg.pack(self.vehicle_encoder)))

    def reply_to(self, link: int):  # noqa: ARG002 - the Transport protocol
        return self.send

    def uplink(self, msg: Msg) -> Msg:
        [parsed] = self.vehicle_parser.parse_buffer(msg.pack(self.ground_encoder))
        return parsed

    def take(self, kind: str) -> list[Msg]:
        out = [m for m in self.received if m.get_type() == kind]
        self.received = [m for m in self.received if m.get_type() != kind]
        return out


class Rig:
    def __init__(self, autopilot: str = "ardupilot", world: SimWorld | None = None) -> None:
        self.world = world or SimWorld()
        personality = PERSONALITIES[autopilot]()
        self.params = ParamServer(bytewise_encoding=personality.bytewise_param_encoding)
        self.vehicle = SimVehicle(VEHICLE, (self.world.start_x_m, self.world.start_y_m),
                                  self.world.start_psi_rad)
        self.wire = Wire()
        self.ap = Autopilot(
            personality, self.vehicle, self.world, SimClock.at_rate(200), self.wire,
            params=self.params, handlers=(self.params,),
            range_sensor=ObstacleSensor(self.world, np.random.default_rng(0)),
            capability_flags=self.params.capability_flag,
        )
        self.ap.start()

    def command(self, command: int, *params: float) -> int:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.ap.handle(self.wire.uplink(mavlink.MAVLink_command_long_message(
            1, 1, command, 0, *p)), 0)
        [ack] = self.wire.take("COMMAND_ACK")
        assert ack.command == command
        return int(ack.result)

    def setpoint(self, vn: float, ve: float, vd: float = 0.0, yaw_rate: float = 0.0,
                 mask: int = 0x05C7, frame: int = mavlink.MAV_FRAME_LOCAL_NED) -> None:
        self.ap.handle(self.wire.uplink(mavlink.MAVLink_set_position_target_local_ned_message(
            self.ap.t_us // 1000, 1, 1, frame, mask, 0, 0, 0, vn, ve, vd, 0, 0, 0, 0,
            yaw_rate)), 0)

    def run(self, seconds: float, setpoint: tuple[float, ...] | None = None) -> None:
        """Advance; with ``setpoint`` answer every 20 ms as the service does."""
        for _ in range(round(seconds * 200)):
            if setpoint is not None and self.ap.clock.step % 4 == 0:
                self.setpoint(*setpoint)
            self.ap.step()

    def take_off(self, alt_m: float = 4.0) -> None:
        assert self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4) == 0
        assert self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m) == 0
        self.run(6.0)
        assert self.ap.phase is Phase.IN_AIR
