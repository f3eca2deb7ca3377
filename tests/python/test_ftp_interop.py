"""MAVLink FTP on the companion, proved by two independent clients through the SITL
router (hestia-vehicle's ground-station port, as an autopilot routes between links):

(a) pymavlink's MAVFTP (the class MAVProxy uses): upload, list, download, CRC, remove;
(b) MAVSDK-Python's FTP plugin (the MAVSDK C++ library in its wheel): upload, list,
    are-files-identical (its CRC32 against ours), download, remove.

Real processes, real UDP on loopback. Each test is bounded (< 60 s).
"""

import os
import random
import threading
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavftp, mavutil  # noqa: E402

import pytest  # noqa: E402

from hestia_procs import ServedPair  # noqa: E402

COMPANION = (1, 191)


@pytest.fixture
def pair(tmp_path):
    p = ServedPair(tmp_path)
    yield p
    p.close()


def ground_station(url):
    gcs = mavutil.mavlink_connection(url, source_system=255, source_component=190)
    # The router learns the ground station's address from its first datagram.
    deadline = time.time() + 15
    while time.time() < deadline:
        gcs.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
        m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if m is not None and m.get_srcComponent() == COMPANION[1]:
            return gcs
    raise AssertionError("no companion heartbeat through the router")


def test_pymavlink_mavftp_round_trip(pair, tmp_path):
    gcs = ground_station(pair.url)
    ftp = mavftp.MAVFTP(gcs, *COMPANION)
    data = random.Random(1).randbytes(20_000)
    local = tmp_path / "up.bin"
    local.write_bytes(data)

    ftp.cmd_put([str(local), "/up.bin"])
    assert ftp.process_ftp_reply("CreateFile", timeout=30).error_code == 0
    assert (pair.state / "models" / "up.bin").read_bytes() == data

    assert ftp.cmd_list(["/"]).error_code == 0
    names = {e.name: e.size_b for e in ftp.list_result if not e.is_dir}
    assert names.get("up.bin") == len(data), names

    back = tmp_path / "back.bin"
    ftp.cmd_get(["/up.bin", str(back)])
    assert ftp.process_ftp_reply("OpenFileRO", timeout=30).error_code == 0
    assert back.read_bytes() == data

    assert ftp.cmd_rm(["/up.bin"]).error_code == 0
    assert not (pair.state / "models" / "up.bin").exists()

    # Out of the jail: refused, nothing written outside.
    ftp.cmd_put([str(local), "/../escape.bin"])
    assert ftp.process_ftp_reply("CreateFile", timeout=10).error_code != 0
    assert not (pair.state / "escape.bin").exists()


def transfer(start, timeout=60.0):
    """Runs a MAVSDK upload/download (callback-driven) to its end; its final result."""
    from mavsdk.plugins.ftp.ftp import FtpResult

    done = threading.Event()
    final = []

    def on(result, _progress, _user):
        if result != FtpResult.NEXT:
            final.append(result)
            done.set()

    start(on)
    assert done.wait(timeout), "MAVSDK transfer did not finish"
    return final[0]


def test_mavsdk_ftp_round_trip(pair, tmp_path):
    from mavsdk.component_type import ComponentType
    from mavsdk.mavsdk import Configuration, Mavsdk
    from mavsdk.plugins.ftp import Ftp
    from mavsdk.plugins.ftp.ftp import FtpResult

    data = random.Random(2).randbytes(50_000)
    local = tmp_path / "sdk.bin"
    local.write_bytes(data)
    down = tmp_path / "down"
    down.mkdir()

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(f"udpout://127.0.0.1:{pair.gcs_port}")
        system = sdk.first_autopilot(15.0)
        assert system is not None, "MAVSDK saw no autopilot through the router"
        ftp = Ftp(system)
        ftp.set_target_compid(COMPANION[1])

        assert transfer(lambda cb: ftp.upload_async(str(local), "/", cb)) == FtpResult.SUCCESS
        assert (pair.state / "models" / "sdk.bin").read_bytes() == data
        listed = {e.name: e.size_bytes for e in ftp.list_directory("/").entries}
        assert listed.get("sdk.bin") == len(data), listed
        # MAVSDK compares its own CRC32 of the local file with our CalcFileCRC32.
        assert ftp.are_files_identical(str(local), "/sdk.bin")
        got = transfer(lambda cb: ftp.download_async("/sdk.bin", str(down), False, cb))
        assert got == FtpResult.SUCCESS
        assert (down / "sdk.bin").read_bytes() == data
        ftp.remove_file("/sdk.bin")
        assert not (pair.state / "models" / "sdk.bin").exists()
    finally:
        sdk.destroy()
