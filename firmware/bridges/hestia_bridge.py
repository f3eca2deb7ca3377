"""hestia_bridge: what every camera bridge shares (hestia_realsense.py, hestia_oakd.py):
the hestia-wire camera protocol and the server that answers each capture request with
the first frame captured after it arrived.

A bridge supplies a camera: an object whose `next()` returns the next `Frame` (depth in
metres, gray, CLOCK_MONOTONIC ns), or None for nothing yet, and raises RuntimeError when
the camera has failed. `serve()` runs the server until SIGTERM or SIGINT.

Installed beside the bridges (/usr/lib/hestia/); in the repository it is
firmware/bridges/hestia_bridge.py, the bridges one folder below it.
"""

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


# --- frames -------------------------------------------------------------------------------


class Frame:
    """One capture: metres, gray, CLOCK_MONOTONIC ns."""

    __slots__ = ("depth_m", "gray", "stamp_ns", "number")

    def __init__(self, depth_m, gray, stamp_ns, number):
        self.depth_m, self.gray, self.stamp_ns, self.number = depth_m, gray, stamp_ns, number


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


def serve(prog, camera, listen, on_demand, what):
    """Serves `camera` on `listen` (HOST:PORT) until SIGTERM or SIGINT; the exit code:
    0 stopped by a signal, 1 the camera failed or the port cannot be had, 2 a bad address."""
    try:
        bridge = Bridge(camera, listen, on_demand)
    except ValueError:
        print(f"{prog}: --listen {listen!r} is not HOST:PORT", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"{prog}: cannot listen on {listen}: {e}", file=sys.stderr)
        return 1
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: bridge.stop.set())
    print(f"{prog}: {what} serving hestia-wire on {bridge.address()}", file=sys.stderr, flush=True)
    try:
        bridge.run()
    except Exception as e:  # noqa: BLE001 - the camera's failure, said in one line
        print(f"{prog}: {e}", file=sys.stderr)
        return 1
    print(f"{prog}: stopped: {bridge.stats}", file=sys.stderr)
    return 0
