"""Drive a SITL protocol server in-process over real MAVLink 2 bytes.

Every message a test sends is packed by a ground tool's own pymavlink encoder (its system and
component ids, its sequence numbers), parsed back by the vehicle side and handed to the server's
``handle``; every message the server emits is packed by the vehicle's encoder (system 1,
component 1) and parsed by each receiving ground tool. Nothing is mocked: the bytes are what
would cross a UDP socket, only the socket is left out (the UDP tests add it).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.handlers import MessageHandler

VEHICLE_IDS = (1, 1)


def _parser() -> mavlink.MAVLink:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = False
    return parser


def _one(parser: mavlink.MAVLink, data: bytes) -> mavlink.MAVLink_message:
    """The single message in ``data`` (a test tool error if the bytes do not parse as one)."""
    parsed = parser.parse_buffer(data)
    if parsed is None or len(parsed) != 1:
        raise AssertionError(f"expected one MAVLink message in {data.hex()}, got {parsed}")
    return parsed[0]


class Ground:
    """One ground tool on the bus: its encoder, its parser and what it has received."""

    def __init__(self, bus: Bus, system: int, component: int) -> None:
        self.bus = bus
        self.ids = (system, component)
        self.encoder = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self.parser = _parser()
        self.uplink_parser = _parser()
        self.inbox: list[mavlink.MAVLink_message] = []

    def send(self, msg: mavlink.MAVLink_message, now_s: float) -> bool:
        """Pack ``msg`` as this tool, parse it on the vehicle side, hand it to the server."""
        parsed = _one(self.uplink_parser, msg.pack(self.encoder))
        return self.bus.server.handle(parsed, self.receive_from_vehicle, now_s)

    def receive_from_vehicle(self, msg: mavlink.MAVLink_message) -> None:
        """The server's ``reply`` for requests from this tool: real bytes, parsed here."""
        parsed = _one(self.parser, msg.pack(self.bus.vehicle_encoder))
        self.inbox.append(parsed)

    def take(self, msg_type: str) -> list[mavlink.MAVLink_message]:
        """Remove and return the received messages of one type (e.g. ``"MISSION_ACK"``)."""
        taken = [m for m in self.inbox if m.get_type() == msg_type]
        self.inbox = [m for m in self.inbox if m.get_type() != msg_type]
        return taken

    def types(self) -> list[str]:
        return [m.get_type() for m in self.inbox]


class Bus:
    """A server and the ground tools around it; ``tick`` broadcasts to all of them."""

    def __init__(self, server: MessageHandler) -> None:
        self.server = server
        self.vehicle_encoder = mavlink.MAVLink(
            None, srcSystem=VEHICLE_IDS[0], srcComponent=VEHICLE_IDS[1]
        )
        self.grounds: list[Ground] = []

    def ground(self, system: int = 255, component: int = 190) -> Ground:
        tool = Ground(self, system, component)
        self.grounds.append(tool)
        return tool

    def tick(self, now_s: float) -> None:
        self.server.tick(now_s, self._broadcast)

    def run(self, t0_s: float, t1_s: float, dt_s: float = 0.02) -> float:
        """Tick from ``t0_s`` to ``t1_s`` (inclusive) every ``dt_s``; return the last time."""
        steps = round((t1_s - t0_s) / dt_s)
        t = t0_s
        for i in range(steps + 1):
            t = t0_s + i * dt_s
            self.tick(t)
        return t

    def _broadcast(self, msg: mavlink.MAVLink_message) -> None:
        for tool in self.grounds:
            tool.receive_from_vehicle(msg)
