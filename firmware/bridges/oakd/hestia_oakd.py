#!/usr/bin/env python3
"""hestia-oakd: a Luxonis OAK-D stereo depth camera (or a depthai recording of one) served
to hestia-firmware over the hestia-wire camera protocol, as its own process.

The firmware's `camera.source = "sitl"` connects to `camera.address`; this bridge listens
there, as hestia-realsense does (firmware/bridges/hestia_bridge.py: one client at a time,
each capture request answered with the first frame captured after it arrived).

On a camera: the two mono cameras (CAM_B left, CAM_C right) into StereoDepth, its depth
aligned to one of them (`--align left|right`) and scaled to `--width x --height`. Depth
is RAW16 millimetres (0 = no return), sent as f32 metres; the gray image is that camera's
rectified image (StereoDepth's rectifiedLeft/Right), because depth aligned to a mono
camera is in its rectified frame: both share one set of intrinsics.

Intrinsics: a depth frame's own `ImgTransformation` (depthai v3 carries the calibration
through rectification and scaling onto each output), so a camera and a recording of it
give the same answer; on a camera `--probe` also prints the device calibration's
`getCameraIntrinsics(socket, width, height)` beside it as a comment. depthai's pixel u
has its centre at u (OpenCV's convention), hestia's at u + 0.5: cx = K[0][2] + 0.5.

Timestamps: a camera's frame carries `getTimestamp()`, the exposure in the host's
std::chrono::steady_clock (depthai syncs the device clock to it), which on Linux is
CLOCK_MONOTONIC (wire clock 1): sent as it is. A recording's frames are stamped at their
arrival here (`time.monotonic_ns()`), as hestia-realsense stamps a recording's.

A recording (`--replay FILE.mcap`) is what depthai's host-only `RecordMessage` node
writes: ImgFrame messages, each depth frame (RAW16, mm, with its ImgTransformation)
followed by the gray frame of the same sequence number (GRAY8 or RAW8; optional).
It plays through a host-only pipeline (`dai.Pipeline(False)` + `ReplayMessage`, no
device), as fast as it is asked for, looping at its end.

    hestia_oakd.py [--listen 127.0.0.1:5770] [--width 640 --height 400 --fps 30]
                   [--device MXID|IP] [--align left|right] [--replay FILE.mcap]
                   [--stamp auto|arrival|camera]
    hestia_oakd.py --probe [--replay FILE.mcap] [--min-range 0.35 --max-range 6.0]

Exit codes: 0 stopped by a signal; 1 the camera failed; 2 bad arguments.
"""

import argparse
import datetime
import math
import os
import sys
import time
from pathlib import Path

# The wire and the server, shared with the other bridges: beside this file when installed
# (/usr/lib/hestia/), one folder up in the repository (firmware/bridges/).
_here = Path(__file__).resolve().parent
sys.path[:0] = [str(d) for d in (_here, _here.parent) if (d / "hestia_bridge.py").exists()]
from hestia_bridge import Frame, serve  # noqa: E402

# How many messages a depth frame's gray partner may lag it by before the gray is given up.
PAIR_WINDOW = 8


# --- frames -------------------------------------------------------------------------------


def depth_metres(frame):
    """A RAW16 depth ImgFrame (mm) as f32 metres, H x W (0 stays 0: no return)."""
    import numpy as np

    import depthai as dai

    if frame.getType() != dai.ImgFrame.Type.RAW16:
        raise RuntimeError(f"a depth frame of type {frame.getType().name}: RAW16 (mm) expected")
    w, h, stride = frame.getWidth(), frame.getHeight(), frame.getStride()
    data = np.asarray(frame.getData(), dtype=np.uint8)
    if stride < 2 * w or data.size < stride * h:
        raise RuntimeError(f"a depth frame of {data.size} bytes for {w} x {h} (stride {stride})")
    # Rows may be padded to the stride: take each row's first w pixels.
    mm = data[: stride * h].reshape(h, stride)[:, : 2 * w].copy().view("<u2")
    # Division, not x 0.001: the nearest f32 to mm / 1000 (2000 mm is exactly 2.0).
    return mm.astype(np.float32) / np.float32(1000.0)


def gray_image(frame, shape):
    """An 8-bit ImgFrame's pixels as H x W uint8, or None when it is not one of `shape`."""
    import numpy as np

    import depthai as dai

    if frame.getType() not in (dai.ImgFrame.Type.GRAY8, dai.ImgFrame.Type.RAW8):
        return None
    w, h, stride = frame.getWidth(), frame.getHeight(), frame.getStride()
    data = np.asarray(frame.getData(), dtype=np.uint8)
    if (h, w) != shape or stride < w or data.size < stride * h:
        return None
    return data[: stride * h].reshape(h, stride)[:, :w].copy()


def is_depth(frame):
    import depthai as dai

    return isinstance(frame, dai.ImgFrame) and frame.getType() == dai.ImgFrame.Type.RAW16


def intrinsics_toml(k, width, height, min_range, max_range, what, calibration=None):
    """The firmware's `[camera.intrinsics]` for a depthai 3 x 3 intrinsic matrix `k`."""
    fx, fy, ppx, ppy = k[0][0], k[1][1], k[0][2], k[1][2]
    lines = [
        f"# {what}: depth {width} x {height}, RAW16 mm,",
        f"# depthai cx {ppx:.4f}, cy {ppy:.4f} (pixel u's centre at u; hestia's at u + 0.5).",
        f"# Field of view {math.degrees(2 * math.atan(width / 2 / fx)):.1f} x "
        f"{math.degrees(2 * math.atan(height / 2 / fy)):.1f} degrees.",
    ]
    if calibration is not None:
        c = calibration
        lines.append(f"# Device calibration at {width} x {height}: fx {c[0][0]:.4f}, fy "
                     f"{c[1][1]:.4f}, cx {c[0][2]:.4f}, cy {c[1][2]:.4f} (unrectified).")
    lines += [
        "[camera.intrinsics]",
        f"width = {width}",
        f"height = {height}",
        f"fx = {fx:.4f}",
        f"fy = {fy:.4f}",
        f"cx = {ppx + 0.5:.4f}",
        f"cy = {ppy + 0.5:.4f}",
        f"min_range = {min_range:g}",
        f"max_range = {max_range:g}",
    ]
    return "\n".join(lines) + "\n"


# --- the camera ---------------------------------------------------------------------------


class OakD:
    """StereoDepth on an OAK-D, or a RecordMessage recording through ReplayMessage."""

    def __init__(self, args):
        import depthai as dai

        self.dai = dai
        self.args = args
        self.playback = args.replay is not None
        self.calibration = None
        self.pending = []  # messages read ahead while pairing (oldest first)
        if self.playback:
            self._open_replay(args.replay)
        else:
            self._open_camera(args)
        try:
            self._first_frame()
        except RuntimeError:
            self.stop()
            raise

    def _first_frame(self):
        # The first depth frame gives the intrinsics; it is kept, to be served first.
        args = self.args
        first = self._read_depth(timeout_s=10)
        if first is None:
            raise RuntimeError("no depth frame" + (f" in {args.replay}" if self.playback else ""))
        self.pending.insert(0, first)
        t = first.getTransformation()
        self.width, self.height = first.getWidth(), first.getHeight()
        if not t.isValid() or tuple(t.getSize()) != (self.width, self.height):
            raise RuntimeError(f"the depth frames carry no intrinsics for {self.width} x "
                               f"{self.height} (ImgTransformation {tuple(t.getSize())})")
        self.k = t.getIntrinsicMatrix()
        if not self.playback:
            device = self.pipeline.getDefaultDevice()
            self.calibration = device.readCalibration().getCameraIntrinsics(
                self.socket, self.width, self.height)
        self.gray_missing = 0

    def _open_replay(self, path):
        dai = self.dai
        if not Path(path).is_file():
            raise RuntimeError(f"no recording at {path}")
        self.what = f"OAK-D recording ({path})"
        # Host-only: no device is looked for, none is needed.
        self.pipeline = dai.Pipeline(False)
        replay = self.pipeline.create(dai.node.ReplayMessage)
        replay.setReplayFile(Path(path))
        replay.setLoop(True)
        # Blocking: the replay waits for this process to take each message (a recording
        # is read as it is asked for, never skipped through).
        self.queue = replay.out.createOutputQueue(maxSize=4, blocking=True)
        self.pipeline.start()

    def _open_camera(self, args):
        dai = self.dai
        try:
            if args.device:
                self.pipeline = dai.Pipeline(dai.Device(dai.DeviceInfo(args.device)))
            else:
                self.pipeline = dai.Pipeline()  # the first OAK found
        except RuntimeError as e:
            raise RuntimeError(f"no OAK camera{' ' + args.device if args.device else ''}: {e}") from e
        p = self.pipeline
        self.socket = dai.CameraBoardSocket.CAM_B if args.align == "left" else dai.CameraBoardSocket.CAM_C
        left = p.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_B)
        right = p.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_C)
        stereo = p.create(dai.node.StereoDepth)
        stereo.setDefaultProfilePreset(dai.node.StereoDepth.PresetMode.ROBOTICS)
        # Left-right check drops occluded pixels (no return) instead of inventing depth.
        stereo.setLeftRightCheck(True)
        stereo.setDepthAlign(self.socket)
        stereo.setOutputSize(args.width, args.height)
        size = (args.width, args.height)
        left.requestOutput(size, type=dai.ImgFrame.Type.GRAY8, fps=args.fps).link(stereo.left)
        right.requestOutput(size, type=dai.ImgFrame.Type.GRAY8, fps=args.fps).link(stereo.right)
        rectified = stereo.rectifiedLeft if args.align == "left" else stereo.rectifiedRight
        # Not blocking, small: the newest frames win, as for a live RealSense.
        self.depth_queue = stereo.depth.createOutputQueue(maxSize=4, blocking=False)
        self.gray_queue = rectified.createOutputQueue(maxSize=4, blocking=False)
        name = p.getDefaultDevice().getDeviceName()
        self.what = f"{name} ({args.align} {args.width}x{args.height}@{args.fps})"
        p.start()

    def _read(self, timeout_s):
        """The next message (a read-ahead one first), or None after `timeout_s`."""
        if self.pending:
            return self.pending.pop(0)
        timeout = datetime.timedelta(seconds=timeout_s)
        try:
            if self.playback:
                return self.queue.get(timeout)
            # A camera: depth and gray arrive on queues of their own, merged here.
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                m = self.depth_queue.tryGet()
                g = self.gray_queue.tryGet()
                if g is not None:
                    self.pending.append(g)
                if m is not None:
                    return m
                if self.pending:
                    return self.pending.pop(0)
                time.sleep(0.002)
            return None
        except self.dai.MessageQueue.QueueException as e:
            raise RuntimeError(f"the pipeline stopped ({'replay' if self.playback else 'camera'}"
                               f" failed; depthai logged why above): {e}") from e

    def _read_depth(self, timeout_s):
        for _ in range(PAIR_WINDOW):
            m = self._read(timeout_s)
            if m is None or is_depth(m):
                return m
        return None

    def probe(self):
        a = self.args
        return intrinsics_toml(self.k, self.width, self.height, a.min_range, a.max_range,
                               self.what, self.calibration)

    def next(self, timeout_s=5):
        """The next depth frame and its gray partner as a Frame (blocks up to `timeout_s`)."""
        import numpy as np

        depth = self._read_depth(timeout_s)
        if depth is None:
            return None
        arrival = time.monotonic_ns()
        depth_m = depth_metres(depth)
        seq = depth.getSequenceNum()
        gray = None
        # Its gray partner: the same sequence number (the same exposure), within a few
        # messages; a later depth frame met on the way is kept for the next call.
        ahead = []
        for _ in range(PAIR_WINDOW):
            m = self._read(0.5)
            if m is None:
                break
            if is_depth(m):
                ahead.append(m)
                if len(ahead) > 1:
                    break
                continue
            if m.getSequenceNum() == seq:
                gray = gray_image(m, depth_m.shape)
                break
            if m.getSequenceNum() > seq:
                ahead.append(m)  # a later frame's gray
                break
        self.pending[:0] = ahead
        if gray is None:
            self.gray_missing += 1
            if self.gray_missing == 1:
                print(f"hestia-oakd: no gray image for depth frame {seq}: gray is 0",
                      file=sys.stderr)
            gray = np.zeros(depth_m.shape, np.uint8)
        stamp = arrival
        mode = self.args.stamp
        if mode == "auto":
            mode = "arrival" if self.playback else "camera"
        if mode == "camera":
            # steady_clock is CLOCK_MONOTONIC on Linux: the exposure, as the host saw it.
            stamp = int(depth.getTimestamp() / datetime.timedelta(microseconds=1)) * 1000
        return Frame(depth_m, gray, stamp, seq)

    def stop(self):
        try:
            self.pipeline.stop()
        except (AttributeError, RuntimeError):
            pass


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="hestia-oakd",
        description="A Luxonis OAK-D's stereo depth served to hestia-firmware over hestia-wire.",
    )
    p.add_argument("--listen", default="127.0.0.1:5770", help="TCP address (camera.address)")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=400)
    p.add_argument("--fps", type=float, default=30)
    p.add_argument("--device", help="the camera's MXID or IP address (default: the first)")
    p.add_argument("--align", choices=["left", "right"], default="left",
                   help="the mono camera depth is aligned to, and the gray image's")
    p.add_argument("--replay", help="play this RecordMessage recording (.mcap) instead of a camera")
    p.add_argument(
        "--stamp",
        choices=["auto", "arrival", "camera"],
        default="auto",
        help="frame stamps: the camera's host-synced timestamp, or the arrival here",
    )
    p.add_argument("--probe", action="store_true", help="print [camera.intrinsics] and exit")
    p.add_argument("--min-range", type=float, default=0.35, help="for --probe (m)")
    p.add_argument("--max-range", type=float, default=6.0, help="for --probe (m)")
    args = p.parse_args(argv)
    if not (1 <= args.width <= 2048 and 1 <= args.height <= 2048):
        p.error(f"--width x --height {args.width} x {args.height} is outside 1..2048")
    return args


def main(argv=None):
    args = parse_args(argv)
    # depthai logs to stdout (its warnings from the import on): everything of this process
    # goes to stderr, and stdout keeps only what --probe prints.
    sys.stdout.flush()
    stdout = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    try:
        camera = OakD(args)
    except ImportError as e:
        print(f"hestia-oakd: depthai is not installed: {e}", file=sys.stderr)
        return 1
    except RuntimeError as e:
        print(f"hestia-oakd: {e}", file=sys.stderr)
        return 1
    try:
        if args.probe:
            stdout.write(camera.probe())
            stdout.flush()
            return 0
        return serve("hestia-oakd", camera, args.listen, on_demand=camera.playback,
                     what=f"{camera.what} {camera.width}x{camera.height}")
    finally:
        camera.stop()


if __name__ == "__main__":
    sys.exit(main())
