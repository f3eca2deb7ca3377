"""Interoperability of hestia-firmware with an independent MAVLink implementation (pymavlink).

(a) pymavlink listens as a ground station: heartbeat fields, component id, MAVLink 2;
(b) pymavlink plays a minimal ArduPilot / PX4 vehicle that hestia-firmware detects, sets
    the mode of, arms, takes off and holds for its first capture with decodable setpoints;
(c) random bytes, truncated and wrong-CRC frames at the firmware's MAVLink port are
    counted and the mission keeps going.

Real processes, real UDP on loopback. Each test is bounded (< 30 s).
"""

import json
import math
import os
import random
import signal
import socket
import subprocess
import time
from pathlib import Path

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
BIN_DIR = Path(os.environ.get("HESTIA_BIN_DIR", ROOT / "target" / "debug"))
FIRMWARE = BIN_DIR / "hestia-firmware"

SAFE_MIN = (-8.0, -8.0, 1.0)
SAFE_MAX = (8.0, 8.0, 9.0)
VIEW = (2.0, -3.0, 6.0)
LOOK_AT = (0.0, 0.0, 2.0)
TYPE_MASK = 8 | 16 | 32 | 64 | 128 | 256 | 2048  # position + yaw


def free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def write_config(tmp_path, endpoint, capture_s=60.0):
    cfg = f"""
[mavlink]
endpoint = "{endpoint}"
system_id = 1
component_id = 191
setpoint_rate_hz = 20.0
request_streams = true

[scene]
origin_ned = [0.0, 0.0, 0.0]

[safety]
safe_min = [{SAFE_MIN[0]}, {SAFE_MIN[1]}, {SAFE_MIN[2]}]
safe_max = [{SAFE_MAX[0]}, {SAFE_MAX[1]}, {SAFE_MAX[2]}]
max_step_m = 3.0
takeoff_height_m = 4.0

[mission]
views = 5
initial_views = [{{ position = [{VIEW[0]}, {VIEW[1]}, {VIEW[2]}], look_at = [{LOOK_AT[0]}, {LOOK_AT[1]}, {LOOK_AT[2]}] }}]

[camera]
source = "none"

[timeouts]
connect_s = 0.0
capture_s = {capture_s}
"""
    path = tmp_path / "firmware.toml"
    path.write_text(cfg)
    return path


class Firmware:
    def __init__(self, config):
        if not FIRMWARE.exists():
            pytest.fail(f"{FIRMWARE} not built (cargo build -p hestia-firmware; HESTIA_BIN_DIR)")
        self.log_path = Path(config).with_suffix(".log")
        self.log = open(self.log_path, "w")
        self.proc = subprocess.Popen(
            [str(FIRMWARE), "--config", str(config), "--start", "--log-json"],
            stdout=subprocess.PIPE,
            stderr=self.log,
            text=True,
        )

    def stop(self, vehicle=None, timeout=10.0):
        """SIGTERM (the vehicle, if any, keeps answering), then the parsed HESTIA_RESULT,
        the exit code and the log."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        deadline = time.time() + timeout
        while self.proc.poll() is None and time.time() < deadline:
            if vehicle is not None:
                vehicle.run(0.05)
            else:
                time.sleep(0.05)
        if self.proc.poll() is None:
            self.proc.kill()
        out, _ = self.proc.communicate()
        self.log.close()
        err = self.log_path.read_text()
        assert time.time() < deadline, f"firmware did not exit within {timeout} s of SIGTERM\n{err[-3000:]}"
        lines = [l for l in out.splitlines() if l.startswith("HESTIA_RESULT ")]
        assert lines, f"no HESTIA_RESULT line\nstdout: {out}\nstderr: {err[-3000:]}"
        return json.loads(lines[-1][len("HESTIA_RESULT "):]), self.proc.returncode, err


def is_mavlink2(msg):
    return msg.get_msgbuf()[0] == 0xFD


def test_ground_station_sees_onboard_controller_heartbeat(tmp_path):
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, dialect="ardupilotmega")
    fw = Firmware(write_config(tmp_path, f"udpout:127.0.0.1:{port}"))
    try:
        beats = []
        deadline = time.time() + 8.0
        while time.time() < deadline and len(beats) < 4:
            m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if m is not None:
                beats.append((time.time(), m))
        assert len(beats) >= 4, "fewer than 4 heartbeats in 8 s"
        for _, m in beats:
            assert m.type == mav.MAV_TYPE_ONBOARD_CONTROLLER
            assert m.autopilot == mav.MAV_AUTOPILOT_INVALID
            assert m.get_srcSystem() == 1
            assert m.get_srcComponent() == mav.MAV_COMP_ID_ONBOARD_COMPUTER == 191
            assert m.mavlink_version == 3
            assert is_mavlink2(m), "heartbeat is not a MAVLink 2 frame"
        period = (beats[-1][0] - beats[0][0]) / (len(beats) - 1)
        assert 0.7 < period < 1.3, f"heartbeat period {period:.2f} s"
    finally:
        result, code, _ = fw.stop()
    assert code == 1 and result["ok"] is False
    assert "before takeoff" in result["reason"]


class MiniVehicle:
    """A minimal ArduPilot or PX4 vehicle in pymavlink: heartbeats, position, attitude and
    gimbal telemetry at 20 Hz, COMMAND_ACK for every command, teleports to setpoints."""

    def __init__(self, conn, autopilot):
        self.conn = conn
        self.autopilot = autopilot
        self.ned = [1.0, 2.0, 0.0]
        self.yaw = 0.0
        self.gimbal_pitch = 0.0
        self.armed = False
        self.mode = 0
        self.t0 = time.time()
        self.commands = []
        self.setpoints = []
        self.gimbal = []
        self.claims = []
        self.last_tx = 0.0
        self.last_hb = 0.0

    def in_control(self):
        if self.autopilot == "px4":
            return self.mode == (6 << 16) and self.armed
        return self.mode == 4 and self.armed and self.ned[2] < -0.5

    def ms(self):
        return int((time.time() - self.t0) * 1000) + 1000

    def send_telemetry(self):
        now = time.time()
        if now - self.last_hb >= 0.5:
            self.last_hb = now
            ap = mav.MAV_AUTOPILOT_PX4 if self.autopilot == "px4" else mav.MAV_AUTOPILOT_ARDUPILOTMEGA
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            self.conn.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, ap, base, self.mode, mav.MAV_STATE_ACTIVE)
        if now - self.last_tx >= 0.05:
            self.last_tx = now
            ms = self.ms()
            self.conn.mav.local_position_ned_send(ms, self.ned[0], self.ned[1], self.ned[2], 0, 0, 0)
            self.conn.mav.attitude_send(ms, 0, 0, self.yaw, 0, 0, 0)
            q = [math.cos(self.gimbal_pitch / 2), 0.0, math.sin(self.gimbal_pitch / 2), 0.0]
            self.conn.mav.gimbal_device_attitude_status_send(0, 0, ms, 0, q, 0, 0, 0, 0)

    def handle(self, m):
        t = m.get_type()
        if t == "COMMAND_LONG":
            self.commands.append((time.time(), m))
            if m.command == mav.MAV_CMD_DO_SET_MODE:
                self.mode = int(m.param2) << 16 if self.autopilot == "px4" else int(m.param2)
            elif m.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = m.param1 == 1.0
            elif m.command == mav.MAV_CMD_NAV_TAKEOFF:
                self.ned[2] = -m.param7
            elif m.command == mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE:
                self.claims.append(m)
            elif m.command == mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW:
                self.gimbal.append(m)
                self.gimbal_pitch = math.radians(m.param1)
            self.conn.mav.command_ack_send(m.command, mav.MAV_RESULT_ACCEPTED)
            if m.command == mav.MAV_CMD_REQUEST_MESSAGE and int(m.param1) == 280:
                # A gimbal manager v2 here, driving the gimbal device 154.
                lim = math.radians(90)
                self.conn.mav.gimbal_manager_information_send(self.ms(), 0, 154, 0, 0, -lim, lim, -lim, lim)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoints.append((time.time(), m))
            if self.in_control():
                self.ned = [m.x, m.y, m.z]
                self.yaw = m.yaw

    def run(self, seconds, until=None):
        deadline = time.time() + seconds
        while time.time() < deadline:
            self.send_telemetry()
            m = self.conn.recv_match(blocking=True, timeout=0.01)
            while m is not None:
                self.handle(m)
                m = self.conn.recv_match(blocking=False)
            if until is not None and until(self):
                return True
        return False


TAKEOFF_M = 4.0


def enu(s):
    """A setpoint's position in ENU (x, y, z) from its NED (north, east, down)."""
    return (s.y, s.x, -s.z)


def at_first_capture(v):
    """The first capture is from where the takeoff left the vehicle (before it nothing is
    seen, so no route reaches the configured view): the teleporting vehicle holds there,
    at the takeoff height, looking at the view's target."""
    return (
        len(v.setpoints) > 0
        and len(v.gimbal) > 0
        and abs(v.ned[2] + TAKEOFF_M) < 0.3
        and abs(enu(v.setpoints[-1][1])[2] - TAKEOFF_M) < 0.3
    )


def expected_yaw_ned(frm):
    yaw_enu = math.atan2(LOOK_AT[1] - frm[1], LOOK_AT[0] - frm[0])
    y = math.pi / 2 - yaw_enu
    return math.atan2(math.sin(y), math.cos(y))


def check_setpoints(v):
    assert len(v.setpoints) >= 20
    for _, s in v.setpoints:
        assert s.coordinate_frame == mav.MAV_FRAME_LOCAL_NED
        assert s.type_mask == TYPE_MASK
        assert s.target_system == 1 and s.target_component == 1
        assert s.get_srcComponent() == 191
        assert is_mavlink2(s)
        # NED (north, east, down) inside the ENU safe box.
        east, north, up = s.y, s.x, -s.z
        for val, lo, hi in ((east, SAFE_MIN[0], SAFE_MAX[0]), (north, SAFE_MIN[1], SAFE_MAX[1]), (up, SAFE_MIN[2], SAFE_MAX[2])):
            assert lo - 1e-4 <= val <= hi + 1e-4, f"setpoint ({s.x}, {s.y}, {s.z}) outside the safe box"
    last = v.setpoints[-1][1]
    here = enu(last)
    # Holding still for the first capture: the last second's setpoints are one point.
    t_end = v.setpoints[-1][0]
    for t, s in v.setpoints:
        if t >= t_end - 1.0:
            assert max(abs(a - b) for a, b in zip(enu(s), here)) < 1e-4, "not holding for the capture"
    assert abs(here[2] - TAKEOFF_M) < 0.3, f"first capture at {here}, not at the takeoff height"
    assert abs(math.remainder(last.yaw - expected_yaw_ned(here), 2 * math.pi)) < 1e-3
    # Streamed at >= 10 Hz: over the last 2 s at least 18 setpoints.
    t_end = v.setpoints[-1][0]
    recent = [t for t, _ in v.setpoints if t >= t_end - 2.0]
    assert len(recent) >= 18, f"{len(recent)} setpoints in 2 s"
    # Camera pitch through the gimbal manager, control claimed first (primary: the
    # companion, 1/191), then MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW in degrees, positive up:
    # looking down at the target.
    assert v.claims, "no MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE"
    c = v.claims[0]
    assert (c.param1, c.param2, c.param3, c.param4, c.param7) == (1, 191, -1, -1, 154)
    assert v.gimbal, "no MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW"
    assert v.claims[0].get_srcComponent() == 191 and c.target_component == 1
    dz = LOOK_AT[2] - here[2]
    horiz = math.hypot(LOOK_AT[0] - here[0], LOOK_AT[1] - here[1])
    assert abs(math.radians(v.gimbal[-1].param1) - math.atan2(dz, horiz)) < 1e-3


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_minimal_vehicle_is_detected_set_to_mode_armed_and_flown(tmp_path, autopilot):
    port = free_udp_port()
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=1, source_component=1, dialect="ardupilotmega"
    )
    fw = Firmware(write_config(tmp_path, f"udpout:127.0.0.1:{port}"))
    v = MiniVehicle(conn, autopilot)
    try:
        reached = v.run(20.0, until=lambda v: at_first_capture(v) and len(v.setpoints) >= 60)
        assert reached, f"vehicle never held for its first capture; commands: {[c.command for _, c in v.commands]}"
    finally:
        result, code, err = fw.stop(v)
    cmds = [c for _, c in v.commands]
    kinds = [c.command for c in cmds]
    mode = next(c for c in cmds if c.command == mav.MAV_CMD_DO_SET_MODE)
    assert mode.param1 == mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    arm = next(c for c in cmds if c.command == mav.MAV_CMD_COMPONENT_ARM_DISARM)
    assert arm.param1 == 1.0
    assert kinds.index(mav.MAV_CMD_DO_SET_MODE) < kinds.index(mav.MAV_CMD_COMPONENT_ARM_DISARM)
    for c in cmds:
        assert c.target_system == 1 and c.target_component == 1 and c.get_srcComponent() == 191
    t_mode = next(t for t, c in v.commands if c.command == mav.MAV_CMD_DO_SET_MODE)
    if autopilot == "ardupilot":
        assert mode.param2 == 4  # GUIDED
        takeoff = next(c for c in cmds if c.command == mav.MAV_CMD_NAV_TAKEOFF)
        assert abs(takeoff.param7 - 4.0) < 1e-6
        assert kinds.index(mav.MAV_CMD_COMPONENT_ARM_DISARM) < kinds.index(mav.MAV_CMD_NAV_TAKEOFF)
    else:
        assert mode.param2 == 6  # OFFBOARD
        assert mav.MAV_CMD_NAV_TAKEOFF not in kinds
        before = [t for t, _ in v.setpoints if t < t_mode]
        assert len(before) >= 10, "PX4 needs a setpoint stream before OFFBOARD"
    check_setpoints(v)
    assert code == 1 and result["ok"] is False
    assert "interrupted by signal" in result["reason"], result["reason"]
    assert result["autopilot"] == autopilot
    assert result["setpoints_sent"] >= len(v.setpoints) - 5


def bad_frames(rng):
    """Random bytes, truncated frames and wrong-CRC frames, each as one datagram."""
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    enc.WIRE_PROTOCOL_VERSION = "2.0"
    good = enc.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0).pack(enc)
    out = {"random": [], "truncated": [], "bad_crc": []}
    for _ in range(30):
        out["random"].append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
        out["truncated"].append(good[: rng.randrange(3, len(good) - 1)])
        b = bytearray(good)
        b[-1] ^= 0x5A
        out["bad_crc"].append(bytes(b))
    return out


def test_malformed_input_is_counted_while_flying(tmp_path):
    fw_port = free_udp_port()
    fw = Firmware(write_config(tmp_path, f"udpin:127.0.0.1:{fw_port}"))
    time.sleep(0.3)
    conn = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{fw_port}", source_system=1, source_component=1, dialect="ardupilotmega"
    )
    v = MiniVehicle(conn, "ardupilot")
    noise = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rng = random.Random(5)
    frames = bad_frames(rng)
    try:
        # Airborne and streaming first, then the noise, while the vehicle keeps flying.
        assert v.run(15.0, until=lambda v: len(v.setpoints) >= 10), "not flying before the noise"
        sent = 0
        n_before = len(v.setpoints)
        for kind in ("random", "truncated", "bad_crc"):
            for d in frames[kind]:
                noise.sendto(d, ("127.0.0.1", fw_port))
                sent += 1
                v.run(0.01)
        v.run(1.5)
        assert at_first_capture(v), "the vehicle is not holding for its first capture"
        assert len(v.setpoints) - n_before >= 30, "setpoints stopped under malformed input"
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0)
        assert hb is not None and hb.get_srcComponent() == 191, "no heartbeat after the noise"
    finally:
        result, code, err = fw.stop(v)
        noise.close()
    m = result["malformed_mavlink"]
    assert m["bad_crc"] >= len(frames["bad_crc"]), m
    assert m["truncated"] >= len(frames["truncated"]), m
    assert m["junk_bytes"] > 0, m
    total = sum(m.values())
    assert total >= 60, m
    assert "interrupted by signal" in result["reason"]
    check_setpoints(v)


class AirborneVehicle(MiniVehicle):
    """Already armed and flying (someone else's mission): EXTENDED_SYS_STATE says in air."""

    def __init__(self, conn, autopilot):
        super().__init__(conn, autopilot)
        self.armed = True
        self.ned = [1.0, 2.0, -6.0]
        self.mode = 5 if autopilot == "ardupilot" else (3 << 16)  # LOITER / POSCTL

    def send_telemetry(self):
        due = time.time() - self.last_tx >= 0.05
        super().send_telemetry()
        if due:
            self.conn.mav.extended_sys_state_send(0, mav.MAV_LANDED_STATE_IN_AIR)


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_an_armed_airborne_vehicle_gets_no_mode_arm_or_takeoff(tmp_path, autopilot):
    """The start interlock against an independent vehicle: with --start the firmware looks,
    refuses, says why, and commands nothing."""
    port = free_udp_port()
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=1, source_component=1, dialect="ardupilotmega"
    )
    fw = Firmware(write_config(tmp_path, f"udpout:127.0.0.1:{port}"))
    v = AirborneVehicle(conn, autopilot)
    try:
        v.run(15.0, until=lambda _: fw.proc.poll() is not None)
    finally:
        result, code, _ = fw.stop(v)
    assert code == 1 and result["ok"] is False
    assert "start refused: vehicle already armed" in result["reason"], result["reason"]
    commanded = {c.command for _, c in v.commands}
    for cmd in (mav.MAV_CMD_DO_SET_MODE, mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_CMD_NAV_TAKEOFF):
        assert cmd not in commanded, f"{cmd} sent to an armed, airborne vehicle"
    assert v.setpoints == [], "no setpoint may reach a vehicle the companion does not control"
