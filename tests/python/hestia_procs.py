"""Shared by the interoperability tests: where the binaries are, free ports, and the SITL
pair (hestia-vehicle routing a ground-station port to an idle hestia-firmware)."""

import os
import socket
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BIN_DIR = Path(os.environ.get("HESTIA_BIN_DIR", ROOT / "target" / "debug"))
FIRMWARE = BIN_DIR / "hestia-firmware"
VEHICLE = BIN_DIR / "hestia-vehicle"
HOST = BIN_DIR / "hestia"
MODEL = ROOT / "models" / "hestia-default.onnx"


COMPANION = (1, 191)


def ground_station(url):
    """A pymavlink ground station at `url`, once the companion's heartbeat answers it (the
    router learns the station's address from its first datagram)."""
    from pymavlink import mavutil

    gcs = mavutil.mavlink_connection(url, source_system=255, source_component=190)
    deadline = time.time() + 15
    while time.time() < deadline:
        gcs.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
        m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if m is not None and m.get_srcComponent() == COMPANION[1]:
            return gcs
    raise AssertionError("no companion heartbeat through the router")


def ack_for(conn, command, timeout=3.0):
    """The result of the companion's COMMAND_ACK for `command` on `conn`, or None."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3)
        if m is not None and m.command == command and m.get_srcComponent() == COMPANION[1]:
            return m.result
    return None


def free_port(kind=socket.SOCK_DGRAM):
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def free_udp_port():
    return free_port(socket.SOCK_DGRAM)


# What the firmware logs once it has heard the autopilot.
FOUND = "flight controller found"


class ServedPair:
    """hestia-vehicle with a ground-station port, and hestia-firmware idle behind it
    (no --start). A ground station reaches the companion through the vehicle's routing
    (one shared link), or with `ground=True` at the companion's own ground link
    (`mavlink.ground_endpoint`, as mavlink-router gives it on a vehicle): `url` and
    `port` are where a ground station talks, either way."""

    def __init__(self, tmp_path, extra_config="", mavlink_config="", ground=False):
        for b in (FIRMWARE, VEHICLE):
            if not b.exists():
                raise RuntimeError(f"{b} not built (cargo build --workspace; HESTIA_BIN_DIR)")
        self.mav_port = free_udp_port()
        self.gcs_port = free_udp_port()
        self.ground_port = free_udp_port() if ground else None
        self.port = self.ground_port or self.gcs_port
        ground_endpoint = f'ground_endpoint = "udpin:127.0.0.1:{self.ground_port}"' if ground else ""
        self.state = tmp_path / "state"
        camera = free_port(socket.SOCK_STREAM)
        self.vehicle_log = open(tmp_path / "vehicle.log", "w")
        self.vehicle = subprocess.Popen(
            [str(VEHICLE), "--mavlink", f"127.0.0.1:{self.mav_port}",
             "--gcs", f"127.0.0.1:{self.gcs_port}", "--camera", f"127.0.0.1:{camera}",
             "--stdin-lifeline"],
            stdin=subprocess.PIPE, stdout=self.vehicle_log, stderr=subprocess.STDOUT,
        )
        config = tmp_path / "firmware.toml"
        config.write_text(f"""
[mavlink]
endpoint = "udpout:127.0.0.1:{self.mav_port}"
{ground_endpoint}
{mavlink_config}
[safety]
safe_min = [-9.5, -9.5, 1.0]
safe_max = [9.5, 9.5, 12.0]
[camera]
source = "none"
[service]
state_directory = "{self.state}"
{extra_config}
""")
        self.config = config
        self.firmware_log_path = tmp_path / "firmware.log"
        self.firmware_log = open(self.firmware_log_path, "w")
        self.start_firmware()

    def start_firmware(self, env=None, timeout=30.0):
        """(Re)starts the firmware, idle, and returns once it has found the flight
        controller: from then on the vehicle routes ground traffic to it (before the
        companion's first datagram the vehicle has nowhere to send it, and on a loaded
        machine a fixed sleep was not always enough). Its log is appended to."""
        found = self.log().count(FOUND) if self.firmware_log_path.exists() else 0
        self.firmware = subprocess.Popen(
            [str(FIRMWARE), "--config", str(self.config)],
            stdout=self.firmware_log, stderr=subprocess.STDOUT,
            env={**os.environ, **(env or {})},
        )
        deadline = time.time() + timeout
        while self.log().count(FOUND) <= found:
            if self.firmware.poll() is not None or time.time() > deadline:
                raise RuntimeError(f"the firmware did not find the vehicle:\n{self.log()[-2000:]}")
            time.sleep(0.05)

    def kill_firmware(self):
        """kill -9: no chance to clean up."""
        self.firmware.kill()
        self.firmware.wait()

    @property
    def url(self):
        return f"udpout:127.0.0.1:{self.port}"

    def log(self):
        return self.firmware_log_path.read_text()

    def close(self):
        for p in (self.firmware, self.vehicle):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
        self.vehicle_log.close()
        self.firmware_log.close()
