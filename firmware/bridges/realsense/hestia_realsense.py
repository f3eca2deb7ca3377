#!/usr/bin/env python3
"""hestia-realsense: an Intel RealSense D4xx depth camera (or a recording of one) served
to hestia-firmware over the hestia-wire camera protocol, as its own process.

The firmware's `camera.source = "sitl"` connects to `camera.address`; this bridge listens
there, as the SITL camera inside `hestia-vehicle` does (one client at a time, a newer
connection replacing the older). Each capture request is answered with the first frame
captured after the request arrived: its z-depths in metres (z16 x the sensor's depth
scale, f32; 0 = no return) and the left infrared image (infra1, y8) as the gray image,
because D4xx depth is computed in the left imager's frame, so both share the depth
stream's intrinsics. Frames are stamped in this machine's CLOCK_MONOTONIC (wire clock 1,
see firmware/wire/src/lib.rs); the firmware maps that clock onto the flight
controller's by TIMESYNC.

Timestamps: with a live camera whose frames are in the host's time domain (librealsense's
`global_time_enabled`, on by default for D4xx: `timestamp_domain.global_time`, host
wall-clock milliseconds of the exposure), the stamp is that instant moved into
CLOCK_MONOTONIC (`monotonic_ns() - (time_ns() - timestamp)`, both read together). In any
other domain (the camera's own hardware clock) and for a recording, it is the frame's
arrival in this process (`time.monotonic_ns()` when librealsense hands it over), which is
later than the exposure by the camera's latency. `--stamp` forces one or the other.

    hestia_realsense.py [--listen 127.0.0.1:5770] [--width 848 --height 480 --fps 30]
                        [--serial SN] [--file REC.bag|REC.db3] [--stamp auto|arrival|camera]
    hestia_realsense.py --probe [--file REC] [--min-range 0.3 --max-range 4.0]

`--probe` prints the camera's `[camera.intrinsics]` for the firmware's config (from the
depth stream profile; hestia puts pixel u's centre at u + 0.5, librealsense at u, so
cx = ppx + 0.5 and cy = ppy + 0.5). `--file` plays a recording in place of a camera,
as fast as it is asked for (not in real time), looping at its end.

Exit codes: 0 stopped by a signal; 1 the camera failed; 2 bad arguments.
"""

import argparse
import math
import sys
import time
from pathlib import Path

# The wire and the server, shared with the other bridges: beside this file when installed
# (/usr/lib/hestia/), one folder up in the repository (firmware/bridges/).
_here = Path(__file__).resolve().parent
sys.path[:0] = [str(d) for d in (_here, _here.parent) if (d / "hestia_bridge.py").exists()]
from hestia_bridge import Frame, serve  # noqa: E402

# --- the camera ---------------------------------------------------------------------------


def intrinsics_toml(intr, depth_scale, min_range, max_range, what):
    """The firmware's `[camera.intrinsics]` for a librealsense depth intrinsics."""
    coeffs = list(getattr(intr, "coeffs", []) or [])
    lines = [
        f"# {what}: depth {intr.width} x {intr.height}, depth scale {depth_scale:g} m,",
        f"# librealsense ppx {intr.ppx:.4f}, ppy {intr.ppy:.4f} (pixel u's centre at u; hestia's at u + 0.5).",
        f"# Field of view {math.degrees(2 * math.atan(intr.width / 2 / intr.fx)):.1f} x "
        f"{math.degrees(2 * math.atan(intr.height / 2 / intr.fy)):.1f} degrees.",
    ]
    if any(abs(c) > 1e-9 for c in coeffs):
        lines.append(f"# WARNING: distortion {intr.model} {coeffs}: hestia assumes none.")
    lines += [
        "[camera.intrinsics]",
        f"width = {intr.width}",
        f"height = {intr.height}",
        f"fx = {intr.fx:.4f}",
        f"fy = {intr.fy:.4f}",
        f"cx = {intr.ppx + 0.5:.4f}",
        f"cy = {intr.ppy + 0.5:.4f}",
        f"min_range = {min_range:g}",
        f"max_range = {max_range:g}",
    ]
    return "\n".join(lines) + "\n"


class RealSense:
    """A pipeline of depth (z16) and infra1 (y8): a live camera, or a recording."""

    def __init__(self, args):
        import pyrealsense2 as rs

        self.rs = rs
        self.args = args
        self.pipe = rs.pipeline()
        cfg = rs.config()
        self.playback = args.file is not None
        if self.playback:
            # Every stream in the file; repeat so a short recording serves a mission.
            cfg.enable_device_from_file(args.file, repeat_playback=True)
        else:
            if args.serial:
                cfg.enable_device(args.serial)
            cfg.enable_stream(rs.stream.depth, args.width, args.height, rs.format.z16, args.fps)
            cfg.enable_stream(
                rs.stream.infrared, 1, args.width, args.height, rs.format.y8, args.fps
            )
        profile = cfg.resolve(self.pipe)
        if self.playback:
            # Before start: set after it, frames were dropped at random. Not in real time:
            # a frame is read when one is asked for.
            profile.get_device().as_playback().set_real_time(False)
        self.profile = self.pipe.start(cfg)
        device = self.profile.get_device()
        self.depth_scale = device.first_depth_sensor().get_depth_scale()
        depth = self.profile.get_stream(rs.stream.depth).as_video_stream_profile()
        self.intrinsics = depth.get_intrinsics()
        try:
            name = device.get_info(rs.camera_info.name)
        except RuntimeError:
            name = "RealSense"
        self.what = f"{name} ({args.file})" if self.playback else name
        self.has_infrared = any(
            s.stream_type() == rs.stream.infrared for s in self.profile.get_streams()
        )
        if not self.has_infrared:
            print("hestia-realsense: no infrared stream: gray image is 0", file=sys.stderr)

    def probe(self):
        a = self.args
        return intrinsics_toml(self.intrinsics, self.depth_scale, a.min_range, a.max_range, self.what)

    def next(self, timeout_ms=5000):
        """The next frame set as a Frame (blocks up to `timeout_ms`)."""
        import numpy as np

        rs = self.rs
        # A frame set may hold a new depth frame with the previous infrared one (or the
        # other way round: a recording's playback delivers them apart): depth and gray
        # are paired by frame number, from the same exposure.
        depth = ir = None
        for _ in range(8):
            frames = self.pipe.wait_for_frames(timeout_ms)
            arrival = time.monotonic_ns()
            d = frames.get_depth_frame()
            i = frames.get_infrared_frame(1) if self.has_infrared else None
            depth = d if d else depth
            ir = i if i else ir
            if depth and (not self.has_infrared or (
                    ir and ir.get_frame_number() == depth.get_frame_number())):
                break
        else:
            if not depth:
                return None
            ir = None  # no infrared frame of this exposure: gray 0
        z = np.asanyarray(depth.get_data())
        depth_m = z.astype(np.float32) * np.float32(self.depth_scale)
        if ir:
            gray = np.asanyarray(ir.get_data()).astype(np.uint8, copy=False)
            if gray.shape != depth_m.shape:
                gray = np.zeros(depth_m.shape, np.uint8)
        else:
            gray = np.zeros(depth_m.shape, np.uint8)
        stamp = arrival
        mode = self.args.stamp
        if mode == "auto":
            global_domain = depth.get_frame_timestamp_domain() in (
                rs.timestamp_domain.global_time,
                rs.timestamp_domain.system_time,
            )
            mode = "camera" if (global_domain and not self.playback) else "arrival"
        if mode == "camera":
            # Host wall-clock ms of the exposure, into CLOCK_MONOTONIC.
            wall, mono = time.time_ns(), time.monotonic_ns()
            stamp = mono - (wall - int(depth.get_timestamp() * 1e6))
        return Frame(depth_m, gray, stamp, depth.get_frame_number())

    def stop(self):
        try:
            self.pipe.stop()
        except RuntimeError:
            pass


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="hestia-realsense",
        description="A RealSense D4xx served to hestia-firmware over hestia-wire.",
    )
    p.add_argument("--listen", default="127.0.0.1:5770", help="TCP address (camera.address)")
    p.add_argument("--width", type=int, default=848)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--fps", type=int, default=30)
    p.add_argument("--serial", help="the camera's serial number (default: the first)")
    p.add_argument("--file", help="play this recording (.bag or .db3) instead of a camera")
    p.add_argument(
        "--stamp",
        choices=["auto", "arrival", "camera"],
        default="auto",
        help="frame stamps: the camera's host-domain timestamp, or the arrival here",
    )
    p.add_argument("--probe", action="store_true", help="print [camera.intrinsics] and exit")
    p.add_argument("--min-range", type=float, default=0.3, help="for --probe (m)")
    p.add_argument("--max-range", type=float, default=4.0, help="for --probe (m)")
    return p.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    try:
        camera = RealSense(args)
    except ImportError as e:
        print(f"hestia-realsense: pyrealsense2 is not installed: {e}", file=sys.stderr)
        return 1
    except RuntimeError as e:
        print(f"hestia-realsense: no camera: {e}", file=sys.stderr)
        return 1
    try:
        if args.probe:
            sys.stdout.write(camera.probe())
            return 0
        i = camera.intrinsics
        return serve("hestia-realsense", camera, args.listen, on_demand=camera.playback,
                     what=f"{camera.what} {i.width}x{i.height}")
    finally:
        camera.stop()


if __name__ == "__main__":
    sys.exit(main())
