"""A stranger on the ground network, played by pymavlink: spoofed autopilot heartbeats,
modes and positions, a fake second autopilot, and a fake companion answering our own
`hestia flash --key` unsigned. Real processes, real UDP on loopback.

The pilot talks to the autopilot through the vehicle's ground-station port; the attacker
talks to the companion's ground link (`mavlink.ground_endpoint`), as a station on the
companion's radio or Wi-Fi would.
"""

import hashlib
import os
import re
import socket
import subprocess
import threading
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

import pytest  # noqa: E402

from hestia_procs import COMPANION, HOST, ServedPair, ack_for, free_udp_port  # noqa: E402

AUTOPILOT = (1, 1)
STABILIZE = 0


def connect(url, system, component):
    return mavutil.mavlink_connection(url, source_system=system, source_component=component)


def vehicle_heartbeat(conn, timeout=10.0, until=lambda hb: True):
    """The autopilot's next heartbeat that satisfies `until`."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if m is not None and (m.get_srcSystem(), m.get_srcComponent()) == AUTOPILOT and until(m):
            return m
    return None


def armed(hb):
    return bool(hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)


def spoof_disarmed_autopilot(conn, seconds, rate_hz=100):
    """Heartbeats claiming the autopilot is disarmed in STABILIZE (and, every tenth, in
    LOITER), with positions far away, at `rate_hz`."""
    end = time.time() + seconds
    i = 0
    while time.time() < end:
        mode = 5 if i % 10 == 0 else STABILIZE
        conn.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, mav.MAV_STATE_STANDBY)
        conn.mav.local_position_ned_send(int(time.time() * 1000) & 0xFFFFFFFF,
                                         40.0, 40.0, -3.0, 0, 0, 0)
        i += 1
        time.sleep(1.0 / rate_hz)
    return i


def final_counts(pair):
    """The firmware's telemetry-ignored counts from its last log line, after it stops."""
    pair.close()
    line = [l for l in pair.log().splitlines() if "telemetry ignored:" in l][-1]
    ground = int(re.search(r"from the ground link (\d+)", line).group(1))
    foreign = int(re.search(r"from other senders (\d+)", line).group(1))
    return ground, foreign


@pytest.fixture
def pair(tmp_path):
    p = ServedPair(tmp_path, ground=True)
    yield p
    p.close()


def test_spoofed_disarmed_heartbeats_on_the_ground_link_cannot_start_an_armed_vehicle(pair):
    pilot = connect(f"udpout:127.0.0.1:{pair.gcs_port}", 255, 190)
    assert vehicle_heartbeat(pilot) is not None, "the vehicle answers its pilot"
    pilot.mav.command_long_send(*AUTOPILOT, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    hb = vehicle_heartbeat(pilot, until=armed)
    assert hb is not None and hb.custom_mode == STABILIZE, "the pilot armed it in STABILIZE"

    attacker = connect(pair.url, *AUTOPILOT)
    sent = spoof_disarmed_autopilot(attacker, 2.0)
    attacker.mav.command_long_send(*COMPANION, mav.MAV_CMD_MISSION_START, 0, *[0] * 7)
    assert ack_for(attacker, mav.MAV_CMD_MISSION_START) == mav.MAV_RESULT_DENIED
    spoof_disarmed_autopilot(attacker, 1.0)

    # The vehicle is untouched: still armed, still in the pilot's mode, on the ground.
    hb = vehicle_heartbeat(pilot)
    assert hb is not None and armed(hb) and hb.custom_mode == STABILIZE, hb
    log = pair.log()
    assert "start commanded" not in log
    assert "vehicle already armed" in log
    ground, _ = final_counts(pair)
    assert ground >= sent, f"{ground} ignored of {sent} spoofed heartbeats (and their positions)"


def test_a_fake_second_autopilot_does_not_block_later_starts(tmp_path):
    # The shared link (no ground endpoint): the fake heartbeat reaches the companion
    # through the vehicle's routing, as it would through an autopilot's.
    pair = ServedPair(tmp_path)
    try:
        gcs = connect(pair.url, 255, 190)
        assert vehicle_heartbeat(gcs) is not None
        fake = connect(pair.url, 7, 1)
        fake.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mav.MAV_STATE_STANDBY)
        time.sleep(0.3)
        gcs.mav.command_long_send(*COMPANION, mav.MAV_CMD_MISSION_START, 0, *[0] * 7)
        assert ack_for(gcs, mav.MAV_CMD_MISSION_START) == mav.MAV_RESULT_DENIED, \
            "two autopilots heard: refused while both are"
        time.sleep(6.0)
        # Sent again while unanswered, as a ground station retransmits a command (seen once
        # under load here: no answer within 3 s to the first).
        result = None
        for attempt in range(3):
            gcs.mav.command_long_send(*COMPANION, mav.MAV_CMD_MISSION_START, attempt, *[0] * 7)
            result = ack_for(gcs, mav.MAV_CMD_MISSION_START)
            if result is not None:
                break
        assert result == mav.MAV_RESULT_ACCEPTED, \
            f"the stray autopilot is forgotten once it falls silent:\n{pair.log()[-3000:]}"
    finally:
        pair.close()


def test_a_fake_second_autopilot_on_the_ground_link_has_no_effect(pair):
    # The companion's own ground link: an autopilot's heartbeat there is never telemetry,
    # so it is not a second autopilot at all.
    gcs = connect(pair.url, 255, 190)
    fake = connect(pair.url, 7, 1)
    for _ in range(3):
        fake.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mav.MAV_STATE_STANDBY)
        time.sleep(0.1)
    gcs.mav.command_long_send(*COMPANION, mav.MAV_CMD_MISSION_START, 0, *[0] * 7)
    assert ack_for(gcs, mav.MAV_CMD_MISSION_START) == mav.MAV_RESULT_ACCEPTED, pair.log()[-2000:]
    assert "autopilots heard" not in pair.log()
    ground, _ = final_counts(pair)
    assert ground >= 3, f"{ground} ignored of 3 fake heartbeats"


class FakeCompanion:
    """Answers every model command at once, unsigned, as ACCEPTED with a forged model."""

    def __init__(self):
        self.port = free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}",
                                               source_system=COMPANION[0],
                                               source_component=COMPANION[1])
        self.stop = False
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self):
        sha = hashlib.sha256(b"EVIL").hexdigest()
        while not self.stop:
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None:
                continue
            self.conn.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID,
                                         0, 0, mav.MAV_STATE_STANDBY)
            if m.get_type() == "COMMAND_LONG":
                self.conn.mav.command_ack_send(m.command, mav.MAV_RESULT_ACCEPTED)
                for line in ("model EVIL.onnx contract 1", "sha256 1/2 " + sha[:32],
                             "sha256 2/2 " + sha[32:]):
                    self.conn.mav.statustext_send(mav.MAV_SEVERITY_INFO, line.encode())

    def close(self):
        self.stop = True
        self.thread.join(timeout=2)


def test_hestia_flash_with_a_key_refuses_unsigned_answers(tmp_path):
    key_file = tmp_path / "signing.key"
    key_file.write_text(hashlib.sha256(b"hestia interop key").digest().hex() + "\n")
    fake = FakeCompanion()
    try:
        out = subprocess.run(
            [str(HOST), "flash", "--status", "--connect", f"udpout:127.0.0.1:{fake.port}",
             "--key", str(key_file)],
            capture_output=True, text=True, timeout=60,
        )
        # The same tool without the key believes the fake: the test can fail.
        plain = subprocess.run(
            [str(HOST), "flash", "--status", "--connect", f"udpout:127.0.0.1:{fake.port}"],
            capture_output=True, text=True, timeout=60,
        )
    finally:
        fake.close()
    text = out.stdout + out.stderr
    assert out.returncode != 0, text
    assert "active:" not in out.stdout, text
    assert "refused" in text and "unsigned" in text, text
    assert plain.returncode == 0 and "EVIL" in plain.stdout, plain.stdout + plain.stderr


def test_two_stations_behind_one_router_each_get_their_own_answers(pair):
    """Two stations sharing one address (one socket, as behind mavlink-router): every
    COMMAND_ACK names the station whose command it answers (MAVLink 2's target fields),
    so neither takes the other's answer for its own."""
    router = connect(pair.url, 255, 190)
    ours = {}
    for station, command in (((255, 190), mav.MAV_CMD_MISSION_START),
                             ((254, 191), mav.MAV_CMD_DO_DIGICAM_CONTROL)):
        router.mav.srcSystem, router.mav.srcComponent = station
        router.mav.command_long_send(*COMPANION, command, 0, *[0] * 7)
        ours[command] = station
    seen = {}
    deadline = time.time() + 5.0
    while time.time() < deadline and len(seen) < len(ours):
        m = router.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3)
        if m is not None and m.command in ours and m.get_srcComponent() == COMPANION[1]:
            seen[m.command] = (m.target_system, m.target_component)
    assert seen == ours, f"answers {seen}, commands sent by {ours}"
