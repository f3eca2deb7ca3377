"""The OAK-D bridge (firmware/bridges/oakd/hestia_oakd.py) without a camera: a recording
made here with depthai's own host-only `RecordMessage` node (no device: `dai.Pipeline(False)`)
of what an OAK-D's StereoDepth gives at 640 x 400 aligned to its left mono camera: RAW16
depth in mm (a flat wall at a known distance and a box in front of it) with the frame's
`ImgTransformation` (the intrinsics), and the rectified mono image (GRAY8), played back
by the bridge through depthai's `ReplayMessage` in a host-only pipeline.

Checked against depthai itself and the wire's table, not against the bridge's code: the
probe's intrinsics (the matrix put in the frames, cx = K[0][2] + 0.5), the frames (RAW16
mm / 1000 in metres, the gray image, stamps in this machine's CLOCK_MONOTONIC between
the request and the answer); then a real `hestia-firmware` flying against
`hestia-vehicle` (its clock 37 s ahead and 50 ppm fast) on the bridge's frames: mapped by
TIMESYNC, posed and fused; and the bridge killed mid-mission.

What needs a device (StereoDepth, the Camera nodes, the device's calibration and clock
sync) is not run here.
"""

import datetime
import math
import subprocess
import time
import tomllib

import numpy as np
import pytest

try:
    import depthai as dai
except ImportError as e:  # the wheel is in tests/requirements.txt: a missing one fails
    raise ImportError(f"depthai: {e}") from e

from camera_bridges import (Served, check_a_bridge_killed_mid_mission_returns,
                            check_a_mission_posed_by_timesync, read_frame, request, run_bridge)
from hestia_procs import FIRMWARE, ROOT

BRIDGE = ROOT / "firmware" / "bridges" / "oakd" / "hestia_oakd.py"
W, H = 640, 400
# An OAK-D's OV9282 mono cameras: 1280 x 800, 71.9 degrees horizontal (Luxonis's
# datasheet), at the 640 x 400 output: fx = 320 / tan(35.95 deg). The principal point is
# a pixel or two off the centre, as a calibration gives it (so the half pixel is seen).
FX = FY = round(320 / math.tan(math.radians(71.9 / 2)), 4)
PPX, PPY = 318.7200, 201.3500
WALL_MM, BOX_MM = 2000, 1200
BOX = (slice(150, 250), slice(260, 380))  # rows, columns
FRAMES = 6


def scene_mm():
    z = np.full((H, W), WALL_MM, np.uint16)
    z[BOX] = BOX_MM
    z[0, 0] = 0  # a hole: no return
    return z


def gray(n):
    """A gradient that changes per frame, so frames can be told apart by their gray."""
    u = np.arange(W, dtype=np.uint32)
    return np.tile(((u + 7 * n) % 256).astype(np.uint8), (H, 1))


def img_frame(n, kind, pixels, intrinsics=True):
    """An ImgFrame as StereoDepth's depth (RAW16) or rectified output (GRAY8) carries it."""
    f = dai.ImgFrame()
    f.setType(kind)
    f.setWidth(W)
    f.setHeight(H)
    f.setStride(W * pixels.itemsize)
    f.setData(pixels.reshape(-1).view(np.uint8))
    f.setSequenceNum(n)
    f.setInstanceNum(dai.CameraBoardSocket.CAM_B)
    t = datetime.timedelta(seconds=1 + n / 30)
    f.setTimestamp(t)
    f.setTimestampDevice(t)
    if intrinsics:
        f.setTransformation(dai.ImgTransformation(W, H, [[FX, 0, PPX], [0, FY, PPY], [0, 0, 1]]))
    return f


def record(path, messages):
    """`messages` written by depthai's RecordMessage, in a host-only pipeline."""
    with dai.Pipeline(False) as p:
        rec = p.create(dai.node.RecordMessage)
        rec.setRecordFile(path)
        q = rec.input.createInputQueue()
        p.start()
        for m in messages:
            q.send(m)
        # The recorder writes from its own thread: let it take the last message.
        time.sleep(1.0)
        p.stop()
    assert path.stat().st_size > 0
    return path


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """Depth then gray for each of FRAMES exposures, as the bridge's camera path pairs them."""
    path = tmp_path_factory.mktemp("oakd") / "wall_and_box.mcap"
    z = scene_mm()
    msgs = []
    for n in range(FRAMES):
        msgs += [img_frame(n, dai.ImgFrame.Type.RAW16, z), img_frame(n, dai.ImgFrame.Type.GRAY8, gray(n))]
    return record(path, msgs)


def bridge(*args):
    return run_bridge(BRIDGE, *args)


def test_probe_prints_the_recordings_intrinsics_for_the_config(recording):
    out = bridge("--probe", "--replay", recording)
    assert out.returncode == 0, out.stderr
    k = tomllib.loads(out.stdout)["camera"]["intrinsics"]
    assert (k["width"], k["height"]) == (W, H)
    assert k["fx"] == pytest.approx(FX, abs=1e-3) and k["fy"] == pytest.approx(FY, abs=1e-3)
    assert k["cx"] == pytest.approx(PPX + 0.5, abs=1e-3)
    assert k["cy"] == pytest.approx(PPY + 0.5, abs=1e-3)
    assert (k["min_range"], k["max_range"]) == (0.35, 6.0)
    assert "Field of view 71.9 x" in out.stdout, out.stdout
    out = bridge("--probe", "--replay", recording, "--min-range", "0.7", "--max-range", "8")
    assert tomllib.loads(out.stdout)["camera"]["intrinsics"]["max_range"] == 8.0


def test_frames_are_metres_gray_and_monotonic_stamps_newer_than_their_request(recording):
    served = Served(BRIDGE, "--replay", recording)
    try:
        conn = served.connect()
        buf, seen = b"", []
        # Past the recording's end: replay loops.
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
            assert d[10, 10] == np.float32(2.0)
            assert np.all(d[BOX] == np.float32(1.2))
            wall = np.ones((H, W), bool)
            wall[BOX] = False
            wall[0, 0] = False
            assert np.all(d[wall] == np.float32(2.0))
            n = (int(f["gray"][0, 0]) // 7) % FRAMES  # which recorded frame
            assert np.array_equal(f["gray"], gray(n))
            seen.append((f["ts_us"], n))
        stamps = [t for t, _ in seen]
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
        # Played in order, none skipped, none twice: each request the next frame.
        order = [n for _, n in seen]
        assert order[0] == 0 and all((b - a) % FRAMES == 1 for a, b in zip(order, order[1:])), seen
        conn.sendall(b"junk" + request(99))
        f, buf = read_frame(conn, buf)
        assert f["seq"] == 99
        conn.close()
    finally:
        rc, err = served.stop()
    assert rc == 0, err
    assert "'frames_sent': 10" in err and "'bad_bytes': 4" in err, err
    assert "no gray image" not in err, err


def test_depth_without_gray_is_served_with_gray_zero(tmp_path):
    path = record(tmp_path / "depth_only.mcap",
                  [img_frame(n, dai.ImgFrame.Type.RAW16, scene_mm()) for n in range(3)])
    served = Served(BRIDGE, "--replay", path)
    try:
        conn = served.connect()
        buf = b""
        for seq in (1, 2, 3, 4):
            conn.sendall(request(seq))
            f, buf = read_frame(conn, buf)
            assert f["depth"][10, 10] == np.float32(2.0) and not f["gray"].any()
        conn.close()
    finally:
        rc, err = served.stop()
    assert rc == 0 and "no gray image for depth frame 0: gray is 0" in err, err


def test_bad_input_is_refused_in_one_line_without_a_traceback(recording, tmp_path):
    not_mcap = tmp_path / "not.mcap"
    not_mcap.write_text("# not a recording\n")
    gray_only = record(tmp_path / "gray_only.mcap",
                       [img_frame(n, dai.ImgFrame.Type.GRAY8, gray(n)) for n in range(3)])
    no_intrinsics = record(tmp_path / "no_intrinsics.mcap",
                           [img_frame(0, dai.ImgFrame.Type.RAW16, scene_mm(), intrinsics=False)])
    cases = [
        (tmp_path / "missing.mcap", "no recording at"),
        (no_intrinsics, "carry no intrinsics"),
        (not_mcap, "the pipeline stopped"),
        (gray_only, "no depth frame in"),
    ]
    for path, said in cases:
        out = bridge("--probe", "--replay", path)
        assert out.returncode == 1 and said in out.stderr, (path, out.stderr)
        assert "Traceback" not in out.stderr, out.stderr
    out = bridge("--replay", recording, "--listen", "nonsense")
    assert out.returncode == 2 and "is not HOST:PORT" in out.stderr, out.stderr
    assert "Traceback" not in out.stderr, out.stderr
    # No OAK here: depthai looks for one (seconds) and says so.
    out = bridge("--probe")
    assert out.returncode == 1 and "no OAK camera: " in out.stderr, out.stderr
    assert "Traceback" not in out.stderr, out.stderr
    out = bridge("--width", "0", "--probe")
    assert out.returncode == 2 and "outside 1..2048" in out.stderr, out.stderr


def test_the_firmware_flies_on_the_bridges_frames_posed_by_timesync(recording, tmp_path):
    """A real mission on the bridge's frames (CLOCK_MONOTONIC): every frame is mapped
    into the flight controller's clock, posed at the vehicle's telemetry and fused (the
    wall 2 m ahead of a 640 x 400, 72 degree camera: a hit for every pixel but the hole)."""
    check_a_mission_posed_by_timesync(BRIDGE, ["--replay", recording], tmp_path, W * H - 1)


def test_a_bridge_killed_mid_mission_the_firmware_holds_then_returns(recording, tmp_path):
    """The bridge's process dies (SIGKILL) after the first view: the firmware's captures
    time out, it says why, flies home and lands, as for any camera stall."""
    check_a_bridge_killed_mid_mission_returns(BRIDGE, ["--replay", recording], tmp_path)


def test_the_oak_d_example_config_is_accepted_and_has_the_recordings_intrinsics():
    assert FIRMWARE.exists(), f"{FIRMWARE} not built (HESTIA_BIN_DIR)"
    path = ROOT / "deploy" / "oak-d.toml"
    out = subprocess.run([str(FIRMWARE), "--check-config", str(path)], capture_output=True,
                         text=True, timeout=30)
    assert out.returncode == 0, (out.stdout, out.stderr)
    k = tomllib.loads(path.read_text())["camera"]["intrinsics"]
    assert (k["width"], k["height"], k["min_range"], k["max_range"]) == (W, H, 0.35, 6.0)
    assert (k["fx"], k["cx"], k["cy"]) == pytest.approx((FX, PPX + 0.5, PPY + 0.5), abs=1e-3)
