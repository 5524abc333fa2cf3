"""The AUTO warning against the real ArduCopter 4.6.2 SITL (../shared/bin/arducopter).

The bundled SITL does not emulate AUTO, so the real autopilot is used: ArduCopter on two UDP
ports (serial0 the ground, serial1 the service), the real ``geoavoid serve`` on serial1, the
paper's example 1 uploaded from the ground as ``geoavoid mission upload`` builds it (home item,
NAV_WAYPOINTs), then a ground station's "start mission": MAV_CMD_DO_SET_MODE AUTO, disarmed
(ArduCopter takes AUTO on the ground once it has a mission and a position). The service must
say at once, in a CRITICAL STATUSTEXT the ground receives through ArduPilot's routing, that AUTO
flies that mission without avoidance. Skipped, saying so, without the binary.

The upload uses the mission protocol directly (no read-back): ArduPilot stores the home item's
altitude in centimetres, so its float32 read back can differ by one ulp from what was sent.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import LinkError, ProtocolError
from geoavoid_mav.ground.transfer import load_for_upload, read_home
from geoavoid_mav.mavlink.commands import run_command
from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.mavlink.mission_client import upload_mission
from geoavoid_mav.mavlink.mission_items import items_from_mission
from tests.tools.net import LOOPBACK, free_udp_ports
from tests.tools.processes import REPO_ROOT

pytestmark = [pytest.mark.real_autopilot, pytest.mark.slow, pytest.mark.flight]

def _arducopter() -> Path:
    """$ARDUCOPTER_SITL, else ../shared/bin/arducopter of the checkout (or of its worktrees)."""
    if os.environ.get("ARDUCOPTER_SITL"):
        return Path(os.environ["ARDUCOPTER_SITL"])
    for root in (REPO_ROOT.parent, REPO_ROOT.parent.parent):
        if (root / "shared" / "bin" / "arducopter").exists():
            return root / "shared" / "bin" / "arducopter"
    return REPO_ROOT.parent / "shared" / "bin" / "arducopter"


ARDUCOPTER = _arducopter()
AP_DIR = ARDUCOPTER.parent
AUTO_TEXT = "geoavoid: AUTO flies the mission WITHOUT avoidance"
ARDUCOPTER_AUTO = 3
DEADLINE_S = 120.0


@pytest.mark.skipif(not ARDUCOPTER.exists(), reason=f"no ArduCopter SITL at {ARDUCOPTER}")
def test_auto_engaged_on_the_uploaded_mission_is_told_at_once(tmp_path: Path) -> None:
    ground, onboard = free_udp_ports(2)
    autopilot = subprocess.Popen(
        [str(ARDUCOPTER), "--model", "quad", "--speedup", "10", "-I", "7", "-w",
         "--home", "47.397742,8.545594,488,0", "--defaults", str(AP_DIR / "copter.parm"),
         "--serial0", f"udpclient:{LOOPBACK}:{ground}",
         "--serial1", f"udpclient:{LOOPBACK}:{onboard}"],
        cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    env = {k: v for k, v in os.environ.items() if k not in ("JOURNAL_STREAM", "GEOAVOID_CONFIG")}
    env["PYTHONPATH"] = str(REPO_ROOT)
    service = subprocess.Popen(
        [sys.executable, "-m", "geoavoid_mav", "serve", "--connect",
         f"udpin:{LOOPBACK}:{onboard}", "--log-dir", str(tmp_path / "logs")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
    )
    texts: list[tuple[int, int, str]] = []

    def keep(msg: mavlink.MAVLink_message) -> None:
        if msg.get_type() == "STATUSTEXT":
            texts.append((msg.get_srcComponent(), int(msg.severity), str(msg.text)))

    try:
        with MavlinkLink.open(f"udpin:{LOOPBACK}:{ground}", source_system=245,
                              source_component=190) as link:
            link.wait_heartbeat(30.0)
            deadline = time.monotonic() + DEADLINE_S
            mission, _ = load_for_upload(REPO_ROOT / "configs/missions/paper_example1.yaml")
            while True:  # HOME_POSITION comes once ArduPilot has a GPS fix
                try:
                    home = read_home(link, timeout_s=2.0, on_message=keep)
                    break
                except (LinkError, ProtocolError):
                    assert time.monotonic() < deadline, "no HOME_POSITION from ArduCopter"
            items = items_from_mission(mission, home, with_home_item=True)
            upload_mission(link, items, timeout_s=0.5, retries=5, on_message=keep)
            assert not any(text == AUTO_TEXT for _, _, text in texts)
            while True:  # AUTO is refused until the EKF has a position
                pending = run_command(link, mavlink.MAV_CMD_DO_SET_MODE,
                                      (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                       ARDUCOPTER_AUTO), check=False, on_message=keep)
                if pending.accepted:
                    break
                assert time.monotonic() < deadline, "ArduCopter refused AUTO throughout"
                time.sleep(0.5)
            engaged = time.monotonic()
            while not any(text == AUTO_TEXT for _, _, text in texts):
                assert time.monotonic() < engaged + 5.0, texts[-10:]
                for msg in link.recv(0.1):
                    keep(msg)
            told_s = time.monotonic() - engaged
    finally:
        service.terminate()
        autopilot.terminate()
        out, _ = service.communicate(timeout=30)
        autopilot.wait(30)
    warning = next(t for t in texts if t[2] == AUTO_TEXT)
    assert warning[:2] == (191, mavlink.MAV_SEVERITY_CRITICAL)
    # Told at once: ArduCopter heartbeats at 1 Hz of its clock (10x here), so the warning is
    # due within a wall second; the bound is the 5 s the loop above allows (it took 3.8 s on
    # a machine at load 16); a warning tied to a later event, or none, still fails.
    print(f"AUTO warning {told_s:.2f} s after the mode change")
    assert told_s < 5.0
    assert "CRITICAL geoavoid serve: AUTO flies the mission WITHOUT avoidance" in out
