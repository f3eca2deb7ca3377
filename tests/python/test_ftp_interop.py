"""MAVLink FTP on the companion, proved by two independent clients through the SITL
router (hestia-vehicle's ground-station port, as an autopilot routes between links):

(a) pymavlink's MAVFTP (the class MAVProxy uses): upload, list, download, CRC, remove;
(b) MAVSDK-Python's FTP plugin (the MAVSDK C++ library in its wheel): upload, list,
    are-files-identical (its CRC32 against ours), download, remove;
(c) two pymavlink clients at once with different source systems, one hostile: sessions
    belong to their sender.

Real processes, real UDP on loopback. Each test is bounded (< 60 s).
"""

import os
import queue
import random
import threading
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavftp, mavutil  # noqa: E402

import pytest  # noqa: E402

from hestia_procs import COMPANION, ServedPair, ground_station  # noqa: E402



@pytest.fixture
def pair(tmp_path):
    p = ServedPair(tmp_path)
    yield p
    p.close()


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


class SharedLink:
    """One UDP socket to the router shared by ground clients with their own source
    systems (several ground stations behind one radio, as the router sees it): a reader
    thread files each FILE_TRANSFER_PROTOCOL by the (system, component) it is addressed
    to. Two sockets would not do: the router answers only the last peer of its port."""

    def __init__(self, conn):
        self.conn = conn
        self.queues = {}
        self.stray = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def client(self, system, component=190):
        q = queue.Queue()
        self.queues[(system, component)] = q
        return FtpMaster(self.conn, system, component, q)

    def run(self):
        while not self.stop.is_set():
            m = self.conn.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True, timeout=0.05)
            if m is None:
                continue
            q = self.queues.get((m.target_system, m.target_component))
            if q is None:
                self.stray.append(m)
            else:
                q.put(m)

    def close(self):
        self.stop.set()
        self.thread.join(timeout=5)


class FtpMaster:
    """What pymavlink's MAVFTP needs of its connection, for one client of a SharedLink:
    `mav` (sending as this client), its source ids, and `recv_match` on its own queue."""

    def __init__(self, conn, system, component, q):
        self.mav = mavutil.mavlink.MAVLink(conn, srcSystem=system, srcComponent=component)
        self.source_system = system
        self.source_component = component
        self.queue = q

    def recv_match(self, type=None, blocking=False, timeout=None, condition=None):
        try:
            if timeout is None and not blocking:
                return self.queue.get_nowait()
            return self.queue.get(timeout=timeout)
        except queue.Empty:
            return None


def test_a_hostile_sender_cannot_touch_another_clients_upload(pair, tmp_path):
    """Two mavftp clients at once, systems 255 and 66: while 255 uploads (pymavlink
    always uses session 0), 66 writes junk into session 0, terminates it and sends
    ResetSessions. 255's file arrives intact; 66's requests on the session it never
    opened get InvalidSession, answered to 66."""
    link = SharedLink(ground_station(pair.url))
    try:
        victim_master, hostile_master = link.client(255), link.client(66)
        victim = mavftp.MAVFTP(victim_master, *COMPANION)
        hostile = mavftp.MAVFTP(hostile_master, *COMPANION)  # its own ResetSessions
        data = random.Random(3).randbytes(60_000)
        local = tmp_path / "victim.bin"
        local.write_bytes(data)

        done = threading.Event()
        sent = {"writes": 0, "resets": 0, "terminates": 0}

        def attack():
            seq = 1000
            n = 0
            while not done.is_set():
                n += 1
                if n % 5 == 0:
                    op = mavftp.FTP_OP(seq, 0, mavftp.OP_ResetSessions, 0, 0, 0, 0, None)
                    sent["resets"] += 1
                elif n % 7 == 0:
                    op = mavftp.FTP_OP(seq, 0, mavftp.OP_TerminateSession, 0, 0, 0, 0, None)
                    sent["terminates"] += 1
                else:
                    junk = bytearray(b"\xee" * 80)
                    offset = 80 * (n % (len(data) // 80))
                    op = mavftp.FTP_OP(seq, 0, mavftp.OP_WriteFile, 80, 0, 0, offset, junk)
                    sent["writes"] += 1
                payload = op.pack()
                payload.extend(bytearray(251 - len(payload)))
                hostile_master.mav.file_transfer_protocol_send(0, *COMPANION, payload)
                seq = (seq + 1) % 65536
                time.sleep(0.003)

        attacker = threading.Thread(target=attack, daemon=True)
        attacker.start()
        try:
            victim.cmd_put([str(local), "/victim.bin"])
            result = victim.process_ftp_reply("CreateFile", timeout=45)
        finally:
            done.set()
            attacker.join(timeout=5)
        assert result.error_code == 0, result
        assert (pair.state / "models" / "victim.bin").read_bytes() == data
        assert sent["writes"] > 50 and sent["resets"] > 10, sent

        # 66's answers came to 66: every WriteFile and TerminateSession on the session it
        # never held got InvalidSession; ResetSessions (its own, none) an ACK.
        time.sleep(0.5)
        replies = []
        while True:
            m = hostile_master.recv_match(timeout=0.2)
            if m is None:
                break
            replies.append(bytes(m.payload))
        by_request = {}
        for p in replies:
            opcode, req_opcode = p[3], p[5]
            by_request.setdefault(req_opcode, []).append((opcode, p[12]))
        for req in (mavftp.OP_WriteFile, mavftp.OP_TerminateSession):
            answers = by_request.get(req, [])
            assert answers, (req, by_request.keys())
            assert all(a == (mavftp.OP_Nack, 4) for a in answers), (req, set(answers))
        assert all(a[0] == mavftp.OP_Ack for a in by_request.get(mavftp.OP_ResetSessions, []))
        assert not link.stray, [(m.target_system, m.target_component) for m in link.stray]
        del hostile
    finally:
        link.close()
