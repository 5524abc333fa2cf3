"""Real autopilots for tests: ArduCopter 4.6.2 SITL and PX4 1.15.4 SIH from ``../shared/bin``.

Each autopilot runs in its own temporary directory with its own instance number (distinct UDP
/ TCP ports), sped up, and is always stopped. A :class:`Monitor` (a pymavlink link of its own,
read by a thread) watches it: readiness to arm, mode, altitude, STATUSTEXT.

The binaries are not part of the project. They are found at ``REPO_ROOT.parent / "shared" /
"bin"`` (or ``$ARDUCOPTER_SITL`` / ``$PX4_SITL_TARBALL``); :func:`arducopter_binary` and
:func:`px4_tarball` return None when absent so a test can skip saying so.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink import mavutil

from tests.tools.net import free_udp_ports
from tests.tools.processes import REPO_ROOT, Process

SHARED_BIN = REPO_ROOT.parent / "shared" / "bin"
#: ArduCopter SITL speed-up: 40 s of EKF settling in ~8 s of wall clock on an idle machine.
ARDUCOPTER_SPEEDUP = 5
#: A test's generous wall-clock limit for the autopilot to become ready to arm.
READY_TIMEOUT_S = 120.0
#: MAV_SYS_STATUS_PREARM_CHECK: ArduPilot sets it in SYS_STATUS health when arming would pass.
PREARM_BIT = 0x10000000


def arducopter_binary() -> Path | None:
    """The ArduCopter SITL binary, or None (the test skips)."""
    path = Path(os.environ.get("ARDUCOPTER_SITL", SHARED_BIN / "arducopter"))
    return path if path.is_file() and os.access(path, os.X_OK) else None


def px4_tarball() -> Path | None:
    """The PX4 SIH tarball, or None (the test skips)."""
    path = Path(os.environ.get("PX4_SITL_TARBALL", SHARED_BIN / "px4-sih-v1.15.4.tar.gz"))
    return path if path.is_file() else None


@dataclass
class Monitor:
    """A ground link that keeps the newest message of each type and every STATUSTEXT."""

    url: str
    latest: dict[str, object] = field(default_factory=dict)
    texts: deque[str] = field(default_factory=lambda: deque(maxlen=500))
    #: (autopilot time_boot_ms when received, text) of each STATUSTEXT
    stamped: deque[tuple[int, str]] = field(default_factory=lambda: deque(maxlen=500))
    #: (time_boot_ms, relative altitude m, mode custom_mode) at each GLOBAL_POSITION_INT
    track: deque[tuple[int, float, int]] = field(default_factory=lambda: deque(maxlen=20000))

    def __post_init__(self) -> None:
        self.conn = mavutil.mavlink_connection(
            self.url, source_system=255, source_component=190, dialect="ardupilotmega"
        )
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        asked = -1e9
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            now = time.monotonic()
            hb = self.latest.get("HEARTBEAT")
            px4 = hb is not None and int(hb.autopilot) == 12  # MAV_AUTOPILOT_PX4: no EKF report
            streaming = "GLOBAL_POSITION_INT" in self.latest and (
                px4 or "EKF_STATUS_REPORT" in self.latest
            )
            if "HEARTBEAT" in self.latest and now - asked > 3.0 and not streaming:
                asked = now
                # GLOBAL_POSITION_INT, SYS_STATUS, EKF_STATUS_REPORT (ArduPilot's readiness)
                for msg_id, hz in ((33, 10.0), (1, 2.0), (193, 2.0)):
                    self.conn.mav.command_long_send(1, 1, 511, 0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0)
            if msg is None or msg.get_srcSystem() != 1 or msg.get_srcComponent() not in (1, 191):
                continue
            kind = msg.get_type()
            if kind == "STATUSTEXT":
                self.texts.append(str(msg.text))
                self.stamped.append((self.boot_ms, str(msg.text)))
            elif msg.get_srcComponent() != 1:
                continue
            self.latest[kind] = msg
            if kind == "GLOBAL_POSITION_INT":
                hb = self.latest.get("HEARTBEAT")
                mode = int(hb.custom_mode) if hb is not None else -1
                self.track.append((int(msg.time_boot_ms), msg.relative_alt / 1000.0, mode))

    @property
    def boot_ms(self) -> int:
        """The autopilot's newest time_boot_ms seen (-1 before any)."""
        return self.track[-1][0] if self.track else -1

    def text_time_ms(self, pattern: str) -> int | None:
        """time_boot_ms at which the first STATUSTEXT containing ``pattern`` arrived."""
        return next((t for t, text in self.stamped if pattern in text), None)

    def altitude_after(self, t_ms: int) -> list[tuple[int, float, int]]:
        """Track samples (time_boot_ms, relative altitude m, custom_mode) from ``t_ms`` on."""
        return [sample for sample in self.track if sample[0] >= t_ms]

    def wait(self, predicate: Callable[[Monitor], bool], timeout_s: float, what: str) -> None:
        """Poll ``predicate(self)`` until true; AssertionError with the last texts if not."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate(self):
                return
            time.sleep(0.1)
        texts = list(self.texts)[-8:]
        raise AssertionError(f"{what} not within {timeout_s} s; last texts: {texts}")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.conn.close()


@dataclass
class RealAutopilot:
    """A running real autopilot and the loopback URLs of its links."""

    name: str  # "ardupilot" or "px4"
    process: Process
    ground_url: str  # for the CLI (udpin on the port the autopilot's GCS link sends to)
    service_url: str  # for `geoavoid serve --connect`
    bridge_url: str  # for the obstacle bridge
    monitor: Monitor
    workdir: Path
    speedup: float


def _arducopter_instance() -> int:
    """An instance whose ports (TCP 5760+10N.., UDP 5501+10N, 9002+10N) are unlikely taken."""
    return 20 + (os.getpid() % 40)


@contextlib.contextmanager
def running_arducopter(
    home: tuple[float, float, float],
    speedup: int = ARDUCOPTER_SPEEDUP,
    heading_deg: float = 0.0,
) -> Iterator[RealAutopilot]:
    """ArduCopter SITL at ``home`` (lat, lon, alt AMSL) facing ``heading_deg`` (from north),
    ready to arm (EKF using GPS)."""
    binary = arducopter_binary()
    if binary is None:  # pragma: no cover - callers skip first
        raise FileNotFoundError("ArduCopter SITL binary not found")
    ground, service, bridge, monitor_port = free_udp_ports(4)
    with tempfile.TemporaryDirectory(prefix="arducopter-") as tmp:
        # SITL's serial3/4 are its simulated GPS: the monitor takes serial5, made MAVLink 2.
        extra = Path(tmp) / "harness.parm"
        extra.write_text("SERIAL5_PROTOCOL 2\n")
        argv = [
            str(binary), "--model", "quad", "--speedup", str(speedup),
            "-I", str(_arducopter_instance()), "-w",
            "--home", f"{home[0]},{home[1]},{home[2]},{heading_deg:.2f}",
            "--defaults", f"{binary.parent / 'copter.parm'},{extra}",
            "--serial0", f"udpclient:127.0.0.1:{ground}",
            "--serial1", f"udpclient:127.0.0.1:{service}",
            "--serial2", f"udpclient:127.0.0.1:{bridge}",
            "--serial5", f"udpclient:127.0.0.1:{monitor_port}",
        ]  # fmt: skip
        process = Process(argv, cwd=Path(tmp))
        monitor = Monitor(f"udpin:127.0.0.1:{monitor_port}")
        try:
            monitor.wait(_ardupilot_ready, READY_TIMEOUT_S, "ArduCopter ready to arm")
            yield RealAutopilot(
                name="ardupilot",
                process=process,
                ground_url=f"udpin:127.0.0.1:{ground}",
                service_url=f"udpin:127.0.0.1:{service}",
                bridge_url=f"udpin:127.0.0.1:{bridge}",
                monitor=monitor,
                workdir=Path(tmp),
                speedup=float(speedup),
            )
        finally:
            monitor.close()
            process.stop()


#: EKF_STATUS_REPORT flags: ArduCopter's position_ok() (mode.cpp refuses GUIDED, AUTO and
#: LOITER with "requires position" without it) wants an absolute horizontal position and not
#: the constant-position mode it sits in before GPS.
EKF_POS_HORIZ_ABS = 16
EKF_CONST_POS_MODE = 128


def _ardupilot_ready(monitor: Monitor) -> bool:
    """Pre-arm checks pass and the EKF has a position: arming alone passes sooner on a busy
    machine, and the take-off's switch to GUIDED then fails."""
    ekf = monitor.latest.get("EKF_STATUS_REPORT")
    if not _prearm_passed(monitor) or ekf is None:
        return False
    flags = int(ekf.flags)
    return bool(flags & EKF_POS_HORIZ_ABS) and not flags & EKF_CONST_POS_MODE


def _prearm_passed(monitor: Monitor) -> bool:
    """SYS_STATUS says the pre-arm checks pass (both autopilots set that bit)."""
    status = monitor.latest.get("SYS_STATUS")
    return status is not None and bool(int(status.onboard_control_sensors_health) & PREARM_BIT)


def run_px4_shutdown(workdir: Path, package: Path, instance: int) -> None:
    """PX4's own shutdown command (the daemon also dies with its process group)."""
    with contextlib.suppress(Exception):
        subprocess.run(
            [str(package / "bin" / "px4-shutdown"), "--instance", str(instance)],
            cwd=workdir, timeout=10, capture_output=True, check=False,
        )  # fmt: skip


#: PX4's fixed ports of instance N (etc/init.d-posix/px4-rc.mavlink): each link sends from its
#: local port to 127.0.0.1 at the remote one. Instance N is system N + 1 (MAV_SYS_ID).
PX4_GCS_REMOTE = 14550
PX4_OFFBOARD_REMOTE = 14540
PX4_PAYLOAD_REMOTE = 14030
#: PX4 SIH speed-up (PX4_SIM_SPEED_FACTOR; its rcS scales the link-loss timeouts with it).
PX4_SPEEDUP = 2


@contextlib.contextmanager
def running_px4(speedup: int = PX4_SPEEDUP, instance: int = 0) -> Iterator[RealAutopilot]:
    """PX4 1.15.4 SIH (airframe 10040) unpacked in a temp dir, ready to arm.

    Its ports are fixed by the instance (no free-port choice): the GCS link to 14550 + N, the
    onboard link to 14540 + N, the payload link (the obstacle bridge) to 14030 + N; the
    monitor gets a MAVLink instance of its own. The CLI and the service know the vehicle as
    system 1, so only instance 0 is usable with them."""
    tarball = px4_tarball()
    if tarball is None:  # pragma: no cover - callers skip first
        raise FileNotFoundError("PX4 SITL tarball not found")
    with tempfile.TemporaryDirectory(prefix="px4-") as tmp:
        root = Path(tmp)
        subprocess.run(["tar", "xzf", str(tarball), "-C", str(root)], check=True)
        package = next(root.glob("px4-sih-*"))
        workdir = root / "work"
        env = dict(os.environ, PX4_SIM_SPEED_FACTOR=str(speedup))
        process = Process([str(package / "run-sih.sh"), str(workdir), str(instance)], env=env)
        (monitor_port,) = free_udp_ports(1)
        monitor = Monitor(f"udpin:127.0.0.1:{monitor_port}")
        try:
            process.wait_for("Startup script returned", READY_TIMEOUT_S)
            _px4_extra_link(package, workdir, instance, monitor_port)
            monitor.wait(_px4_ready, READY_TIMEOUT_S, "PX4 ready to arm")
            yield RealAutopilot(
                name="px4",
                process=process,
                ground_url=f"udpin:127.0.0.1:{PX4_GCS_REMOTE + instance}",
                service_url=f"udpin:127.0.0.1:{PX4_OFFBOARD_REMOTE + instance}",
                bridge_url=f"udpin:127.0.0.1:{PX4_PAYLOAD_REMOTE + instance}",
                monitor=monitor,
                workdir=workdir,
                speedup=float(speedup),
            )
        finally:
            monitor.close()
            run_px4_shutdown(workdir, package, instance)
            process.stop()


def _px4_extra_link(package: Path, workdir: Path, instance: int, remote_port: int) -> None:
    """One more forwarding MAVLink instance of PX4 for the monitor (``px4-mavlink start``),
    so the CLI keeps the GCS link's port to itself (once PX4's start script has run)."""
    done = subprocess.run(
        [str(package / "bin" / "px4-mavlink"), "--instance", str(instance), "start", "-x",
         "-u", str(18590 + instance), "-o", str(remote_port), "-r", "1000000", "-f"],
        cwd=workdir, capture_output=True, text=True, timeout=30, check=False,
    )  # fmt: skip
    if "Maximum" in done.stdout + done.stderr or "ERROR" in done.stdout + done.stderr:
        raise AssertionError(f"px4-mavlink start failed: {done.stdout}{done.stderr}")


def _px4_ready(monitor: Monitor) -> bool:
    """PX4 reports its pre-arm checks in SYS_STATUS like ArduPilot, and a home position."""
    return _prearm_passed(monitor) and "GLOBAL_POSITION_INT" in monitor.latest
