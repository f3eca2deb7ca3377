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
import signal
import socket
import struct
import sys
import threading
import time
import zlib

# --- hestia-wire (firmware/wire/src/lib.rs), version 1 -----------------------------------

WIRE_VERSION = 1
REQUEST_MAGIC = b"HCRQ"
FRAME_MAGIC = b"HDPF"
REQUEST_LEN = 16
FRAME_HEADER_LEN = 36
MAX_DIM = 2048
CLOCK_VEHICLE = 0
CLOCK_MONOTONIC = 1


def crc32(data):
    """CRC-32/IEEE, as the wire's (zlib's is the same polynomial, init and xor-out)."""
    return zlib.crc32(data) & 0xFFFFFFFF


def encode_request(seq):
    head = REQUEST_MAGIC + struct.pack("<HHI", WIRE_VERSION, 0, seq)
    return head + struct.pack("<I", crc32(head))


def decode_requests(buf):
    """The capture requests at the front of `buf` (a bytearray, consumed): sequence
    numbers, and how many bytes were garbage (resynchronised on the next magic)."""
    seqs, junk = [], 0
    while True:
        start = buf.find(REQUEST_MAGIC)
        if start < 0:
            # Keep what may be the start of a magic split across reads.
            keep = next((k for k in (3, 2, 1) if buf.endswith(REQUEST_MAGIC[:k])), 0)
            junk += len(buf) - keep
            del buf[: len(buf) - keep]
            return seqs, junk
        if start > 0:
            junk += start
            del buf[:start]
        if len(buf) < REQUEST_LEN:
            return seqs, junk
        (crc,) = struct.unpack_from("<I", buf, 12)
        version, _, seq = struct.unpack_from("<HHI", buf, 4)
        if crc != crc32(bytes(buf[:12])) or version != WIRE_VERSION:
            junk += 1
            del buf[:1]
            continue
        seqs.append(seq)
        del buf[:REQUEST_LEN]


def encode_frame(seq, timestamp_us, depth_m, gray, clock=CLOCK_MONOTONIC):
    """A depth frame: `depth_m` (float32 metres, H x W, row-major) and `gray` (uint8,
    H x W) stamped `timestamp_us` of `clock`."""
    import numpy as np

    height, width = depth_m.shape
    if gray.shape != depth_m.shape:
        raise ValueError(f"gray {gray.shape} and depth {depth_m.shape} differ")
    if not (1 <= width <= MAX_DIM and 1 <= height <= MAX_DIM):
        raise ValueError(f"{width} x {height} is outside 1..{MAX_DIM}")
    payload = np.ascontiguousarray(depth_m, dtype="<f4").tobytes() + np.ascontiguousarray(
        gray, dtype=np.uint8
    ).tobytes()
    head = FRAME_MAGIC + struct.pack(
        "<HHIQHHII",
        WIRE_VERSION,
        clock,
        seq,
        timestamp_us,
        width,
        height,
        len(payload),
        crc32(payload),
    )
    return head + struct.pack("<I", crc32(head)) + payload


# --- the camera ---------------------------------------------------------------------------


class Frame:
    """One capture: metres, gray, CLOCK_MONOTONIC ns."""

    __slots__ = ("depth_m", "gray", "stamp_ns", "number")

    def __init__(self, depth_m, gray, stamp_ns, number):
        self.depth_m, self.gray, self.stamp_ns, self.number = depth_m, gray, stamp_ns, number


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


# --- the server ---------------------------------------------------------------------------


class Bridge:
    """Capture thread + TCP server: requests wait for the first frame newer than them."""

    def __init__(self, camera, listen, on_demand):
        self.camera = camera
        self.on_demand = on_demand
        self.lock = threading.Condition()
        self.latest = None
        self.failed = None
        self.stop = threading.Event()
        host, port = listen.rsplit(":", 1)
        self.server = socket.create_server((host, int(port)), reuse_port=False)
        self.server.settimeout(0.2)
        self.wanted = threading.Event()
        self.stats = {"requests": 0, "frames_sent": 0, "bad_bytes": 0, "connections": 0}

    def address(self):
        return "%s:%d" % self.server.getsockname()[:2]

    def capture_loop(self):
        """Live: every frame, the newest kept. Playback: one frame each time one is
        wanted (a recording read as fast as it is asked for, never skipped through)."""
        try:
            while not self.stop.is_set():
                if self.on_demand:
                    if not self.wanted.wait(0.2):
                        continue
                    # One frame per frame wanted: a recording is never read ahead (a
                    # frame read ahead would be replaced, unserved, by the next).
                    self.wanted.clear()
                try:
                    f = self.camera.next()
                except RuntimeError as e:
                    if self.stop.is_set():
                        return
                    raise RuntimeError(f"no frame from the camera: {e}") from e
                if f is None:
                    continue
                with self.lock:
                    self.latest = f
                    self.lock.notify_all()
        except Exception as e:  # noqa: BLE001 - reported, then the process exits 1
            with self.lock:
                self.failed = e
                self.lock.notify_all()

    def frame_after(self, t_ns):
        """The first frame stamped after `t_ns` (None when stopping or failed)."""
        with self.lock:
            if self.latest is None or self.latest.stamp_ns <= t_ns:
                self.wanted.set()
            while not self.stop.is_set() and self.failed is None:
                if self.latest is not None and self.latest.stamp_ns > t_ns:
                    return self.latest
                self.lock.wait(0.2)
            return None

    def serve_client(self, conn):
        conn.settimeout(0.2)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        buf = bytearray()
        while not self.stop.is_set() and self.failed is None:
            try:
                data = conn.recv(4096)
            except socket.timeout:
                continue
            except OSError:
                return
            if not data:
                return
            arrived = time.monotonic_ns()
            buf += data
            seqs, junk = decode_requests(buf)
            self.stats["bad_bytes"] += junk
            # Only the newest request still matters to the firmware; each is answered,
            # the older ones with the same frame.
            for seq in seqs:
                self.stats["requests"] += 1
                f = self.frame_after(arrived)
                if f is None:
                    return
                msg = encode_frame(seq, f.stamp_ns // 1000, f.depth_m, f.gray)
                try:
                    conn.sendall(msg)
                except OSError:
                    return
                self.stats["frames_sent"] += 1

    def run(self):
        threading.Thread(target=self.capture_loop, name="capture", daemon=True).start()
        while not self.stop.is_set():
            if self.failed is not None:
                raise self.failed
            try:
                conn, _ = self.server.accept()
            except socket.timeout:
                continue
            self.stats["connections"] += 1
            with conn:
                self.serve_client(conn)
        if self.failed is not None:
            raise self.failed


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
        bridge = Bridge(camera, args.listen, on_demand=camera.playback)
        for s in (signal.SIGTERM, signal.SIGINT):
            signal.signal(s, lambda *_: bridge.stop.set())
        print(
            f"hestia-realsense: {camera.what} {camera.intrinsics.width}x{camera.intrinsics.height}"
            f" serving hestia-wire on {bridge.address()}",
            file=sys.stderr,
            flush=True,
        )
        try:
            bridge.run()
        except Exception as e:  # noqa: BLE001
            print(f"hestia-realsense: {e}", file=sys.stderr)
            return 1
        print(f"hestia-realsense: stopped: {bridge.stats}", file=sys.stderr)
        return 0
    finally:
        camera.stop()


if __name__ == "__main__":
    sys.exit(main())
