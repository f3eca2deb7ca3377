"""Shared by the camera bridges' tests (test_realsense_bridge.py, test_oakd_bridge.py): a
bridge served on a free port, the wire read independently of the bridges' own code
(firmware/wire/src/lib.rs's table), and a real mission flown on a bridge's frames."""

import json
import os
import re
import shlex
import signal
import socket
import struct
import subprocess
import sys
import time
import zlib

import numpy as np

from hestia_procs import FIRMWARE, VEHICLE, free_port, free_udp_port

# The bridges' interpreter: this one, or HESTIA_BRIDGE_PYTHON (a command line: e.g. an
# aarch64 Python under qemu-user, to run a bridge as a Pi would).
PYTHON = shlex.split(os.environ.get("HESTIA_BRIDGE_PYTHON", "")) or [sys.executable]


def run_bridge(script, *args, **kw):
    """`script` run to its end with `args`: the CompletedProcess (text)."""
    return subprocess.run([*PYTHON, str(script), *map(str, args)], capture_output=True,
                          text=True, timeout=60, **kw)


class Served:
    """`script` with `args` (its recording named there) serving on a free port."""

    def __init__(self, script, *args):
        self.port = free_port(socket.SOCK_STREAM)
        self.proc = subprocess.Popen(
            [*PYTHON, str(script), *map(str, args), "--listen", f"127.0.0.1:{self.port}"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def connect(self):
        deadline = time.time() + 20
        while True:
            try:
                return socket.create_connection(("127.0.0.1", self.port), timeout=10)
            except OSError:
                assert self.proc.poll() is None, self.proc.communicate()
                assert time.time() < deadline, "the bridge never listened"
                time.sleep(0.1)

    def stop(self):
        self.proc.send_signal(signal.SIGTERM)
        out, err = self.proc.communicate(timeout=20)
        return self.proc.returncode, err


def request(seq):
    head = b"HCRQ" + struct.pack("<HHI", 1, 0, seq)
    return head + struct.pack("<I", zlib.crc32(head))


def read_frame(conn, buf):
    """One frame off `conn` as the wire's table lays it out, checked; and the rest."""
    while len(buf) < 36:
        buf += conn.recv(1 << 20)
    magic, version, clock, seq, ts, w, h, length, pcrc, hcrc = struct.unpack_from(
        "<4sHHIQHHIII", buf)
    assert (magic, version) == (b"HDPF", 1)
    assert hcrc == zlib.crc32(buf[:32])
    assert length == w * h * 5
    while len(buf) < 36 + length:
        buf += conn.recv(1 << 20)
    payload = buf[36:36 + length]
    assert pcrc == zlib.crc32(payload)
    depth = np.frombuffer(payload[:w * h * 4], "<f4").reshape(h, w)
    gray = np.frombuffer(payload[w * h * 4:], np.uint8).reshape(h, w)
    return {"clock": clock, "seq": seq, "ts_us": ts, "depth": depth, "gray": gray}, buf[36 + length:]


def fly_on_bridge(script, source_args, tmp_path, views, during=None):
    """hestia-vehicle (its clock 37 s ahead and 50 ppm fast) and `hestia-firmware
    --start` whose camera is `script` serving with `source_args` (its recording);
    `during(served, log_path)` runs while the mission flies. The firmware's exit code,
    log, report, and the bridge's exit code and stderr."""
    for b in (FIRMWARE, VEHICLE):
        assert b.exists(), f"{b} not built (HESTIA_BIN_DIR)"
    served = Served(script, *source_args)
    mav = free_udp_port()
    vehicle_log = open(tmp_path / "vehicle.log", "w")
    vehicle = subprocess.Popen(
        [str(VEHICLE), "--mavlink", f"127.0.0.1:{mav}",
         "--camera", f"127.0.0.1:{free_port(socket.SOCK_STREAM)}",
         "--clock-offset-s", "37", "--clock-drift-ppm", "50", "--stdin-lifeline"],
        stdin=subprocess.PIPE, stdout=vehicle_log, stderr=subprocess.STDOUT)
    probe = run_bridge(script, "--probe", *source_args)
    assert probe.returncode == 0, probe.stderr
    config = tmp_path / "firmware.toml"
    config.write_text(f"""
[mavlink]
endpoint = "udpout:127.0.0.1:{mav}"
[safety]
safe_min = [-9.5, -9.5, 1.0]
safe_max = [9.5, 9.5, 12.0]
[mission]
views = {views}
[planner]
name = "frontier"
[service]
state_directory = "{tmp_path / 'state'}"
[recorder]
enabled = false
[camera]
source = "sitl"
address = "127.0.0.1:{served.port}"
{probe.stdout}""")
    log_path = tmp_path / "firmware.log"
    try:
        with open(log_path, "w") as log_file:
            fw = subprocess.Popen([str(FIRMWARE), "--config", str(config), "--start"],
                                  stdout=subprocess.PIPE, stderr=log_file, text=True)
            if during is not None:
                during(served, log_path)
            out, _ = fw.communicate(timeout=240)
    finally:
        vehicle.stdin.close()
        vehicle.wait(timeout=30)
        rc, err = (served.stop() if served.proc.poll() is None
                   else (served.proc.returncode, served.proc.communicate()[1]))
    log = log_path.read_text()
    result = next((l for l in out.splitlines() if l.startswith("HESTIA_RESULT ")), None)
    assert result is not None, log[-4000:]
    return fw.returncode, log, json.loads(result[len("HESTIA_RESULT "):]), rc, err


def kill_after_first_view(served, log_path):
    """For fly_on_bridge's `during`: SIGKILL the bridge once the first view is fused."""
    deadline = time.time() + 120
    while "view 1/" not in log_path.read_text():
        assert time.time() < deadline, log_path.read_text()[-3000:]
        time.sleep(0.2)
    served.proc.kill()


def check_a_mission_posed_by_timesync(script, source_args, tmp_path, hits):
    """A real mission on a bridge's frames (CLOCK_MONOTONIC): every frame mapped into the
    flight controller's clock (37 s ahead of its boot), posed and fused with `hits` hits."""
    code, log, report, rc, err = fly_on_bridge(script, source_args, tmp_path, views=2)
    mapped = re.findall(r"companion monotonic (\d+) us is flight controller (\d+) us", log)
    fused = re.findall(r"view \d+/\d+ fused at .*?: (\d+) hits", log)
    assert code == 0 and len(mapped) >= 2 and len(fused) >= 2, log[-4000:]
    assert all(int(fc) > 37_000_000 for _, fc in mapped), mapped
    assert all(int(h) == hits for h in fused), fused
    assert report["views_taken"] >= 2 and report["unposed_frames"] == 0, report
    assert report["landed"], report
    assert rc == 0, err


def check_a_bridge_killed_mid_mission_returns(script, source_args, tmp_path):
    """The bridge SIGKILLed after the first view: the mission ends for the camera, home."""
    code, _, report, rc, _ = fly_on_bridge(script, source_args, tmp_path, views=10,
                                           during=kill_after_first_view)
    assert rc == -signal.SIGKILL
    assert code == 1 and not report["ok"], report
    assert "camera" in report["reason"], report
    assert 1 <= report["views_taken"] < 10 and report["landed"], report
