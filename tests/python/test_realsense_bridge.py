"""The RealSense bridge (firmware/bridges/realsense/hestia_realsense.py) without a camera:
a recording made here with librealsense's own `software_device` (a flat wall at a known
distance and a box in front of it, a D435's published 848 x 480 depth intrinsics, depth
scale 1 mm), played back by the bridge through an ordinary librealsense pipeline.

Checked against librealsense itself, not against the bridge's code: the probe's
intrinsics (and cx = ppx + 0.5, from `rs2_deproject_pixel_to_point`), the frames as the
wire format documents them (firmware/wire/src/lib.rs, decoded here independently):
z16 x depth scale in metres, the infrared image as the gray one, stamps in this machine's
CLOCK_MONOTONIC between the request and the answer; then a real `hestia-firmware` flying
against `hestia-vehicle` (its clock 37 s ahead and 50 ppm fast) on the bridge's frames:
mapped by TIMESYNC, posed and fused.

pyrealsense2's wheel needs the system's libusb-1.0-0 even without a camera
(scripts/test.sh installs it where it can).
"""

import subprocess
import time
import tomllib

import numpy as np
import pytest

try:
    import pyrealsense2 as rs
except ImportError as e:  # the wheel is in tests/requirements.txt: a missing library fails
    raise ImportError(f"pyrealsense2 (libusb-1.0-0 installed?): {e}") from e

from camera_bridges import (Served, check_a_bridge_killed_mid_mission_returns,
                            check_a_mission_posed_by_timesync, read_frame, request, run_bridge)
from hestia_procs import FIRMWARE, ROOT

BRIDGE = ROOT / "firmware" / "bridges" / "realsense" / "hestia_realsense.py"
W, H = 848, 480
# A D435's depth stream at 848 x 480, as librealsense reports it (realsense-ros issue
# 2788's `rs-enumerate-devices -c`, its 640 x 360 profile scaled by 1.325, the same
# sensor crop: fx 320.1729 x 1.325).
FX = FY = 424.2291
PPX, PPY = 423.4263, 234.5463
DEPTH_SCALE = 0.001
WALL_MM, BOX_MM = 2000, 1200
BOX = (slice(180, 300), slice(344, 504))  # rows, columns
FRAMES = 6


def intrinsics():
    i = rs.intrinsics()
    i.width, i.height, i.fx, i.fy, i.ppx, i.ppy = W, H, FX, FY, PPX, PPY
    i.model = rs.distortion.brown_conrady
    i.coeffs = [0.0] * 5
    return i


def scene_mm():
    z = np.full((H, W), WALL_MM, np.uint16)
    z[BOX] = BOX_MM
    z[0, 0] = 0  # a hole: no return
    return z


def infrared(n):
    """A gradient that changes per frame, so frames can be told apart by their gray."""
    u = np.arange(W, dtype=np.uint32)
    return np.tile(((u + 7 * n) % 256).astype(np.uint8), (H, 1))


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A recording as a D435 would leave it: depth (z16) and infrared 1 (y8)."""
    path = tmp_path_factory.mktemp("rs") / "wall_and_box.db3"
    dev = rs.software_device()
    dev.register_info(rs.camera_info.name, "Intel RealSense D435I (software_device)")
    sensor = dev.add_sensor("Stereo Module")

    def stream(kind, index, uid, fmt, bpp):
        s = rs.video_stream()
        s.type, s.index, s.uid = kind, index, uid
        s.width, s.height, s.fps, s.bpp, s.fmt = W, H, 30, bpp, fmt
        s.intrinsics = intrinsics()
        return sensor.add_video_stream(s)

    depth = stream(rs.stream.depth, 0, 0, rs.format.z16, 2)
    ir = stream(rs.stream.infrared, 1, 1, rs.format.y8, 1)
    sensor.add_read_only_option(rs.option.depth_units, DEPTH_SCALE)
    recorder = rs.recorder(str(path), dev)
    sensor.open([depth, ir])
    queue = rs.frame_queue(16)
    sensor.start(queue)
    z = scene_mm()
    for n in range(FRAMES):
        for profile, pixels, bpp in ((depth, z, 2), (ir, infrared(n), 1)):
            f = rs.software_video_frame()
            f.pixels = pixels.tobytes()
            f.stride, f.bpp = W * bpp, bpp
            f.timestamp = 1000.0 + n * 1000.0 / 30
            f.domain = rs.timestamp_domain.hardware_clock
            f.frame_number = n
            f.profile = profile.as_video_stream_profile()
            sensor.on_video_frame(f)
        time.sleep(0.03)
    sensor.stop()
    sensor.close()
    del recorder
    assert path.stat().st_size > 0
    return path


def bridge(*args):
    return run_bridge(BRIDGE, *args)


def test_probe_prints_the_recordings_intrinsics_for_the_config(recording):
    out = bridge("--probe", "--file", recording)
    assert out.returncode == 0, out.stderr
    k = tomllib.loads(out.stdout)["camera"]["intrinsics"]
    assert (k["width"], k["height"]) == (W, H)
    assert k["fx"] == pytest.approx(FX, abs=1e-3) and k["fy"] == pytest.approx(FY, abs=1e-3)
    assert k["cx"] == pytest.approx(PPX + 0.5, abs=1e-3)
    assert k["cy"] == pytest.approx(PPY + 0.5, abs=1e-3)
    assert (k["min_range"], k["max_range"]) == (0.3, 4.0)
    out = bridge("--probe", "--file", recording, "--min-range", "0.6", "--max-range", "6")
    assert tomllib.loads(out.stdout)["camera"]["intrinsics"]["max_range"] == 6.0


def test_librealsense_deprojection_is_our_pinhole_with_cx_ppx_plus_half():
    """hestia: pixel u's ray is (u + 0.5 - cx) / fx; librealsense's deprojection of
    pixel coordinate u is (u - ppx) / fx. They agree only with cx = ppx + 0.5."""
    k = intrinsics()
    cx, cy = PPX + 0.5, PPY + 0.5
    for u, v in [(0, 0), (423, 234), (847, 479), (100, 400)]:
        d = 2.0
        x, y, z = rs.rs2_deproject_pixel_to_point(k, [float(u), float(v)], d)
        ours = ((u + 0.5 - cx) / FX * d, (v + 0.5 - cy) / FY * d, d)
        assert (x, y, z) == pytest.approx(ours, abs=1e-5)
        naive = (u + 0.5 - PPX) / FX * d
        assert abs(naive - x) > 1e-3  # cx = ppx is half a pixel off


def test_frames_are_metres_infrared_and_monotonic_stamps_newer_than_their_request(recording):
    served = Served(BRIDGE, "--file", recording)
    try:
        conn = served.connect()
        buf, seen = b"", []
        # Past the recording's end: playback loops.
        for seq in range(1, FRAMES + 4):
            sent = time.monotonic_ns() // 1000
            conn.sendall(request(seq))
            f, buf = read_frame(conn, buf)
            got = time.monotonic_ns() // 1000
            assert f["seq"] == seq and f["clock"] == 1, f
            assert sent < f["ts_us"] <= got, (sent, f["ts_us"], got)
            d = f["depth"]
            assert d.shape == (H, W) and d.dtype == np.float32
            assert d[0, 0] == 0.0
            assert d[10, 10] == np.float32(WALL_MM * DEPTH_SCALE)
            assert np.all(d[BOX] == np.float32(BOX_MM * DEPTH_SCALE))
            wall = np.ones((H, W), bool)
            wall[BOX] = False
            wall[0, 0] = False
            assert np.allclose(d[wall], 2.0)
            n = (int(f["gray"][0, 0]) // 7) % FRAMES  # which recorded frame
            assert np.array_equal(f["gray"], infrared(n))
            seen.append((f["ts_us"], n))
        stamps = [t for t, _ in seen]
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
        # Played in order, none skipped, none twice: each request the next frame.
        order = [n for _, n in seen]
        assert all((b - a) % FRAMES == 1 for a, b in zip(order, order[1:])), seen
        # Garbage before a request is skipped: the stream resynchronises.
        conn.sendall(b"junk" + request(99))
        f, buf = read_frame(conn, buf)
        assert f["seq"] == 99
        conn.close()
    finally:
        rc, err = served.stop()
    assert rc == 0, err
    assert "'frames_sent': 10" in err and "'bad_bytes': 4" in err, err


def test_the_firmware_flies_on_the_bridges_frames_posed_by_timesync(recording, tmp_path):
    """A real mission on the bridge's frames (CLOCK_MONOTONIC): every frame is mapped
    into the flight controller's clock, posed at the vehicle's telemetry and fused (the
    wall 2 m ahead of a 848 x 480, 90 degree camera: a hit for every pixel but the hole)."""
    check_a_mission_posed_by_timesync(BRIDGE, ["--file", recording], tmp_path, W * H - 1)


def test_a_bridge_killed_mid_mission_the_firmware_holds_then_returns(recording, tmp_path):
    """The bridge's process dies (SIGKILL) after the first view: the firmware's captures
    time out, it says why, flies home and lands, as for any camera stall."""
    check_a_bridge_killed_mid_mission_returns(BRIDGE, ["--file", recording], tmp_path)


def test_the_example_camera_configs_are_accepted_and_d435i_has_the_d435s_intrinsics():
    assert FIRMWARE.exists(), f"{FIRMWARE} not built (HESTIA_BIN_DIR)"
    for name in ("d435i.toml", "d455.toml", "hestia.toml"):
        path = ROOT / "deploy" / name
        out = subprocess.run([str(FIRMWARE), "--check-config", str(path)], capture_output=True,
                             text=True, timeout=30)
        assert out.returncode == 0, (name, out.stdout, out.stderr)
    k = tomllib.loads((ROOT / "deploy" / "d435i.toml").read_text())["camera"]["intrinsics"]
    assert (k["width"], k["height"], k["min_range"], k["max_range"]) == (W, H, 0.3, 4.0)
    assert (k["fx"], k["cx"], k["cy"]) == pytest.approx((FX, PPX + 0.5, PPY + 0.5), abs=1e-3)
