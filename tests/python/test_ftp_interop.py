"""MAVLink FTP on the companion, proved by two independent clients through the SITL
router (hestia-vehicle's ground-station port, as an autopilot routes between links):

(a) pymavlink's MAVFTP (the class MAVProxy uses): upload, list, download, CRC, remove;
(b) MAVSDK-Python's FTP plugin (the MAVSDK C++ library in its wheel): upload, list,
    are-files-identical (its CRC32 against ours), download, remove.

Real processes, real UDP on loopback. Each test is bounded (< 60 s).
"""

import asyncio
import os
import random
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


def test_mavsdk_ftp_round_trip(pair, tmp_path):
    mavsdk = pytest.importorskip("mavsdk")
    data = random.Random(2).randbytes(50_000)
    local = tmp_path / "sdk.bin"
    local.write_bytes(data)
    down = tmp_path / "down"
    down.mkdir()

    async def run():
        drone = mavsdk.System()
        await drone.connect(system_address=f"udpout://127.0.0.1:{pair.gcs_port}")
        async for state in drone.core.connection_state():
            if state.is_connected:
                break
        await drone.ftp.set_target_compid(COMPANION[1])
        async for _ in drone.ftp.upload(str(local), "/"):
            pass
        entries = await drone.ftp.list_directory("/")
        listed = getattr(entries, "files", entries)
        assert any("sdk.bin" in str(e) for e in listed), entries
        assert await drone.ftp.are_files_identical(str(local), "/sdk.bin")
        async for _ in drone.ftp.download("/sdk.bin", str(down), False):
            pass
        await drone.ftp.remove_file("/sdk.bin")

    asyncio.run(asyncio.wait_for(run(), timeout=60))
    assert (down / "sdk.bin").read_bytes() == data
    assert not (pair.state / "models" / "sdk.bin").exists()
