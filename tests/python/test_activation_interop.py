"""Flashing a policy over the link, driven by pymavlink (mavftp for the upload, a
COMMAND_LONG for the activation) through the SITL router:

(a) the shipped model uploads, checks and activates; the firmware reports its SHA-256;
(b) a corrupt file, a truncated model, a model of another contract version, an oversize
    upload, a path out of the models directory, a symlink out of it, and an activation
    while armed are each refused with the reason, the active model's SHA-256 unchanged;
(c) `kill -9` of the firmware at each step of an activation, then a restart: the active
    model is the old one or the new one, whole.

Real processes, real UDP on loopback.
"""

import hashlib
import json
import os
import time
import zlib

os.environ["MAVLINK20"] = "1"
from pymavlink import mavftp  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

import onnx  # noqa: E402
import pytest  # noqa: E402

from hestia_procs import COMPANION, MODEL, ServedPair, ground_station  # noqa: E402

MODEL_COMMAND = mav.MAV_CMD_USER_1
ACTIVATE, STATUS = 1, 3


def ftp_crc32(data):
    """MAVLink FTP's CRC32 (PX4's and ArduPilot's: zlib's polynomial, seed 0, no final
    inversion)."""
    return zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF


def upload(gcs, local, remote, quick=False):
    ftp = mavftp.MAVFTP(gcs, *COMPANION)
    # Whole payloads, more in flight: loopback takes it (mavftp's defaults suit radios).
    ftp.ftp_settings.write_size = 239
    ftp.ftp_settings.write_qsize = 20
    if quick:
        # mavftp waits 3.7 s of silence before it calls a transfer over; 0.3 s on loopback.
        ftp.ftp_settings.read_retry_time = 0.2
        ftp.ftp_settings.idle_detection_time = 0.3
    ftp.cmd_put([str(local), remote])
    return ftp.process_ftp_reply("CreateFile", timeout=60).error_code


def model_command(gcs, action, crc=0, timeout=90.0):
    """Sends the model command; the final COMMAND_ACK result and the STATUSTEXTs after it."""
    gcs.mav.command_long_send(*COMPANION, MODEL_COMMAND, 0, action, crc >> 16, crc & 0xFFFF, 0, 0, 0, 0)
    result, texts = None, []
    deadline = time.time() + timeout
    while time.time() < deadline:
        m = gcs.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.5)
        if m is None or m.get_srcComponent() != COMPANION[1]:
            if result is not None and m is None:
                break
            continue
        if m.get_type() == "COMMAND_ACK" and m.command == MODEL_COMMAND:
            if m.result == mav.MAV_RESULT_IN_PROGRESS:
                continue
            result = m.result
            deadline = min(deadline, time.time() + 1.5)
        elif m.get_type() == "STATUSTEXT" and result is not None:
            texts.append(m.text)
        # Accepted: the name line and the two SHA-256 halves; refused: the reason.
        if (result == mav.MAV_RESULT_ACCEPTED and len(texts) >= 3) or (
            result is not None and result != mav.MAV_RESULT_ACCEPTED and texts
        ):
            break
    return result, texts


def sha_of(texts):
    halves = {t[:10]: t[11:] for t in texts if t.startswith("sha256 ")}
    return halves.get("sha256 1/2", "") + halves.get("sha256 2/2", "")


def active_sha(gcs):
    result, texts = model_command(gcs, STATUS)
    return sha_of(texts) if result == mav.MAV_RESULT_ACCEPTED else None


def flash(gcs, local, name):
    data = local.read_bytes()
    assert upload(gcs, local, f"/{name}") == 0
    return model_command(gcs, ACTIVATE, ftp_crc32(data))


def other_contract(tmp_path):
    m = onnx.load(str(MODEL))
    for p in m.metadata_props:
        if p.key == "hestia.contract_version":
            p.value = str(int(p.value) + 100)
    out = tmp_path / "other.onnx"
    onnx.save(m, str(out))
    return out


@pytest.fixture
def pair(tmp_path):
    p = ServedPair(tmp_path, extra_config="max_upload_mb = 4")
    yield p
    p.close()


def test_flash_activate_and_refusals(pair, tmp_path):
    gcs = ground_station(pair.url)
    assert active_sha(gcs) is None, "nothing activated yet"
    t0 = time.time()
    result, texts = flash(gcs, MODEL, "good.onnx")
    took = time.time() - t0
    good = hashlib.sha256(MODEL.read_bytes()).hexdigest()
    assert result == mav.MAV_RESULT_ACCEPTED, texts
    assert sha_of(texts) == good, texts
    print(f"upload + check + activation of {MODEL.stat().st_size} bytes: {took:.1f} s")

    corrupt = tmp_path / "corrupt.onnx"
    corrupt.write_bytes(os.urandom(20_000))
    truncated = tmp_path / "truncated.onnx"
    truncated.write_bytes(MODEL.read_bytes()[: MODEL.stat().st_size // 2])
    for local, reason in [
        (corrupt, "not a valid ONNX model"),
        (truncated, "not a valid ONNX model"),
        (other_contract(tmp_path), "contract"),
    ]:
        result, texts = flash(gcs, local, local.name)
        assert result == mav.MAV_RESULT_DENIED, (local.name, texts)
        assert any(reason in t for t in texts), (local.name, texts)
        assert active_sha(gcs) == good, local.name

    # A truncated upload of a new model (the link dropped mid-file): activating the whole
    # file's CRC32 finds no upload that matches.
    m = onnx.load(str(MODEL))
    m.metadata_props.add(key="hestia.note", value="never arrived whole")
    whole = tmp_path / "whole.onnx"
    onnx.save(m, str(whole))
    partial = tmp_path / "partial.onnx"
    partial.write_bytes(whole.read_bytes()[: whole.stat().st_size * 2 // 3])
    assert upload(gcs, partial, "/partial.onnx") == 0
    result, texts = model_command(gcs, ACTIVATE, ftp_crc32(whole.read_bytes()))
    assert result == mav.MAV_RESULT_DENIED and any("no upload with CRC32" in t for t in texts), texts
    assert active_sha(gcs) == good

    big = tmp_path / "big.bin"
    big.write_bytes(os.urandom(5 << 20))
    assert upload(gcs, big, "/big.bin") != 0, "over max_upload_mb"
    assert not (pair.state / "models" / "big.bin").exists(), "a refused upload leaves nothing"
    outside = tmp_path / "outside"
    outside.mkdir()
    os.symlink(outside, pair.state / "models" / "link")
    for remote in ["/../escape.onnx", "/link/escape.onnx"]:
        assert upload(gcs, corrupt, remote) != 0, remote
    assert not any(outside.iterdir()) and not (pair.state / "escape.onnx").exists()
    assert active_sha(gcs) == good

    # Armed: refused before anything is checked.
    gcs.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5,
                          condition="HEARTBEAT.base_mode & 128 and HEARTBEAT.type == 2") is not None
    result, texts = model_command(gcs, ACTIVATE, ftp_crc32(MODEL.read_bytes()))
    assert result == mav.MAV_RESULT_DENIED
    assert "refused while armed" in texts, texts
    gcs.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
    assert active_sha(gcs) == good


def store_state(state_dir):
    """The store as a restarted firmware would find it: the state file and its model."""
    path = state_dir / "active" / "state.json"
    if not path.exists():
        return None
    active = json.loads(path.read_text())["active"]
    data = (state_dir / "active" / os.path.basename(active["path"])).read_bytes()
    assert hashlib.sha256(data).hexdigest() == active["sha256"], "a partial model file"
    return active["sha256"]


@pytest.mark.parametrize("step", ["Copy", "Check", "Place", "Commit"])
def test_kill_9_during_activation_leaves_old_or_new(tmp_path, step):
    good = hashlib.sha256(MODEL.read_bytes()).hexdigest()
    # A second valid model: the shipped one with one more metadata entry.
    m = onnx.load(str(MODEL))
    m.metadata_props.add(key="hestia.note", value="second")
    second = tmp_path / "second.onnx"
    onnx.save(m, str(second))
    new = hashlib.sha256(second.read_bytes()).hexdigest()

    pair = ServedPair(tmp_path)
    try:
        gcs = ground_station(pair.url)
        assert flash(gcs, MODEL, "good.onnx")[0] == mav.MAV_RESULT_ACCEPTED
        # Restarted with the test hook: the next activation stops at `step`.
        pair.kill_firmware()
        pair.start_firmware(env={"HESTIA_PAUSE_ACTIVATION_AT": step})
        gcs = ground_station(pair.url)
        assert upload(gcs, second, "/second.onnx") == 0
        crc = ftp_crc32(second.read_bytes())
        gcs.mav.command_long_send(*COMPANION, MODEL_COMMAND, 0, ACTIVATE, crc >> 16, crc & 0xFFFF, 0, 0, 0, 0)
        deadline = time.time() + 60
        while f"activation paused at {step}" not in pair.log():
            assert time.time() < deadline, pair.log()[-2000:]
            time.sleep(0.05)
        pair.kill_firmware()
        assert store_state(pair.state) == good, "killed before the commit: the old model"
        pair.start_firmware()
        gcs = ground_station(pair.url)
        assert active_sha(gcs) == good
        # And the activation, done again, completes.
        assert model_command(gcs, ACTIVATE, crc)[0] == mav.MAV_RESULT_ACCEPTED
        assert active_sha(gcs) == new == store_state(pair.state)
    finally:
        pair.close()


def test_a_flood_of_uploads_stops_at_the_quota_and_leaves_nothing(tmp_path):
    """200 uploads at the per-file cap (1 MiB) against a 4 MiB quota: 4 fit, every later
    one is refused and leaves no file, and the models directory never holds more."""
    pair = ServedPair(tmp_path, extra_config="max_upload_mb = 1\nmax_upload_total_mb = 4")
    try:
        gcs = ground_station(pair.url)
        local = tmp_path / "capped.bin"
        local.write_bytes(os.urandom(1 << 20))
        models = pair.state / "models"
        results = []
        for i in range(200):
            results.append(upload(gcs, local, f"/flood-{i:03}.bin", quick=True))
            held = sum(f.stat().st_size for f in models.rglob("*") if f.is_file())
            assert held <= 4 << 20, f"{held} bytes held after upload {i}"
        accepted = [i for i, r in enumerate(results) if r == 0]
        assert accepted == [0, 1, 2, 3], accepted
        on_disk = sorted(f.name for f in models.iterdir())
        assert on_disk == [f"flood-{i:03}.bin" for i in range(4)], on_disk
    finally:
        pair.close()
