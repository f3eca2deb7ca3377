"""MAVLink 2 signing, against pymavlink's implementation: a keyed companion takes signed
FTP and commands from a peer with the key, signs what it sends, and refuses (and counts)
the same traffic unsigned, with a wrong key, or replayed.

Real processes, real UDP on loopback, through the SITL router.
"""

import hashlib
import os
import re
import socket
import subprocess
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavftp, mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

import pytest  # noqa: E402

from hestia_procs import COMPANION, HOST, MODEL, ServedPair, ack_for  # noqa: E402

KEY = hashlib.sha256(b"hestia interop key").digest()
MODEL_STATUS = [3, 0, 0, 0, 0, 0, 0]  # MAV_CMD_USER_1, action 3: report the active model


@pytest.fixture
def pair(tmp_path):
    key_file = tmp_path / "signing.key"
    key_file.write_text(KEY.hex() + "\n")
    # Keyed, the companion believes only signed frames on a shared link, the autopilot's
    # too, and the simulated autopilot does not sign: the ground has its own link.
    p = ServedPair(tmp_path, mavlink_config=f'signing_key_file = "{key_file}"', ground=True)
    yield p
    p.close()


def connect(url, key=None):
    gcs = mavutil.mavlink_connection(url, source_system=255, source_component=190)
    if key is not None:
        gcs.setup_signing(key, sign_outgoing=True, link_id=1)
    return gcs


def companion_heartbeat(gcs, timeout=10.0):
    """A heartbeat from the companion that the connection accepted (a keyed pymavlink
    drops unsigned frames and frames it cannot verify)."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
        m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if m is not None and m.get_srcComponent() == COMPANION[1]:
            return m
    return None


def refused(pair):
    """The firmware's final signing counts (logged when it stops)."""
    pair.close()
    line = [l for l in pair.log().splitlines() if "signing refused:" in l][-1]
    return {k: int(v) for k, v in re.findall(r"(unsigned|MAVLink 1|bad signature|replayed) (\d+)", line)}


def test_a_keyed_peer_flashes_and_starts(pair, tmp_path):
    gcs = connect(pair.url, KEY)
    hb = companion_heartbeat(gcs)
    assert hb is not None, "no verifiable companion heartbeat: our signatures are not pymavlink's"
    assert hb.get_header().incompat_flags & 1, "the companion signs what it sends"

    ftp = mavftp.MAVFTP(gcs, *COMPANION)
    local = tmp_path / "m.bin"
    local.write_bytes(os.urandom(4000))
    ftp.cmd_put([str(local), "/m.bin"])
    assert ftp.process_ftp_reply("CreateFile", timeout=30).error_code == 0
    assert (pair.state / "models" / "m.bin").read_bytes() == local.read_bytes()

    # Our own ground tool, keyed the same way: uploads, activates, reports the SHA-256.
    # Its own link id: two senders sharing (system, component, link) would share one
    # timestamp stream, and the slower one's frames would read as replays.
    key_file = tmp_path / "signing.key"
    out = subprocess.run(
        [str(HOST), "flash", str(MODEL), "--connect", pair.url, "--key", str(key_file),
         "--link-id", "2"],
        capture_output=True, text=True, timeout=120,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert hashlib.sha256(MODEL.read_bytes()).hexdigest() in out.stdout

    gcs.mav.command_long_send(*COMPANION, mav.MAV_CMD_MISSION_START, 0, *[0] * 7)
    assert ack_for(gcs, mav.MAV_CMD_MISSION_START) == mav.MAV_RESULT_ACCEPTED
    counts = refused(pair)
    assert counts["bad signature"] == 0 and counts["replayed"] == 0, counts


def test_no_key_a_wrong_key_and_a_replay_are_refused_and_counted(pair):
    plain = connect(pair.url)
    plain.mav.command_long_send(*COMPANION, mav.MAV_CMD_MISSION_START, 0, *[0] * 7)
    assert ack_for(plain, mav.MAV_CMD_MISSION_START) is None
    ftp = mavftp.MAVFTP(plain, *COMPANION)
    assert ftp.cmd_list(["/"]).error_code != 0, "unsigned FTP must get no answer"

    wrong = connect(pair.url, hashlib.sha256(b"not the key").digest())
    wrong.mav.command_long_send(*COMPANION, mav.MAV_CMD_MISSION_START, 0, *[0] * 7)
    assert ack_for(wrong, mav.MAV_CMD_MISSION_START) is None

    # A captured signed frame, sent twice: the first is fresh, the second a replay.
    keyed = connect(pair.url, KEY)
    assert companion_heartbeat(keyed) is not None
    frame = keyed.mav.command_long_encode(*COMPANION, mav.MAV_CMD_USER_1, 0, *MODEL_STATUS).pack(keyed.mav)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.sendto(frame, ("127.0.0.1", pair.port))
    time.sleep(0.5)
    raw.sendto(frame, ("127.0.0.1", pair.port))
    time.sleep(0.5)

    counts = refused(pair)
    assert counts["unsigned"] >= 2, counts  # the start command and the FTP list at least
    assert counts["bad signature"] >= 1, counts
    assert counts["replayed"] == 1, counts
    # No mission was started by any of it.
    assert "start commanded" not in pair.log()


def signing_timestamp(seconds_ago=0.0):
    """A MAVLink signing timestamp (10 us units since 2015-01-01 UTC) `seconds_ago`."""
    return int((time.time() - 1420070400 - seconds_ago) * 1e5)


def test_a_signed_command_recorded_before_a_restart_is_refused_after_it(pair):
    keyed = connect(pair.url, KEY)
    assert companion_heartbeat(keyed) is not None
    # Recorded off the air as it was sent: answered once.
    frame = keyed.mav.command_long_encode(*COMPANION, mav.MAV_CMD_USER_1, 0, *MODEL_STATUS).pack(keyed.mav)
    # (Sent from the station's own socket: the ground link answers its latest sender.)
    keyed.write(frame)
    assert ack_for(keyed, mav.MAV_CMD_USER_1) is not None, "the fresh command is answered"

    # A clean restart (the floor is saved at shutdown), then the recording played back,
    # and a frame signed 30 days ago with the key.
    pair.firmware.terminate()
    pair.firmware.wait(timeout=10)
    pair.start_firmware()
    listener = connect(pair.url, KEY)
    assert companion_heartbeat(listener) is not None, "the companion is back"
    listener.write(frame)
    assert ack_for(listener, mav.MAV_CMD_USER_1) is None, "a replay after a restart is refused"
    old = connect(pair.url)
    old.setup_signing(KEY, sign_outgoing=True, link_id=3, initial_timestamp=signing_timestamp(30 * 86400))
    old.mav.command_long_send(*COMPANION, mav.MAV_CMD_USER_1, 0, *MODEL_STATUS)
    assert ack_for(old, mav.MAV_CMD_USER_1) is None, "a frame signed 30 days ago is refused"

    # The same key and a timestamp of now still commands it: the refusals were the
    # timestamps', not the key's.
    fresh = connect(pair.url)
    fresh.setup_signing(KEY, sign_outgoing=True, link_id=4, initial_timestamp=signing_timestamp())
    fresh.mav.command_long_send(*COMPANION, mav.MAV_CMD_USER_1, 0, *MODEL_STATUS)
    assert ack_for(fresh, mav.MAV_CMD_USER_1) is not None
    counts = refused(pair)
    assert counts["replayed"] >= 2, counts
    assert "signing timestamp" in pair.log() and "saved" in pair.log()
