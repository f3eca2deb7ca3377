"""The flight recorder, read by independent tools: the Python `mcap` reader with
`mcap-protobuf-support` decodes every message of every channel of a SITL mission's
recording, the schemas are Foxglove's, and a file cut at a random byte still yields its
whole chunks.

Real processes: `hestia sitl` (vehicle and firmware on loopback).
"""

import json
import random
import subprocess

import pytest
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.VoxelGrid_pb2 import VoxelGrid
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

from hestia_procs import HOST

VIEWS = 3


class JsonDecoderFactory:
    """The JSON channels (plans, MAVLink datagrams) need no schema."""

    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    keep = tmp_path_factory.mktemp("sitl")
    out = subprocess.run(
        [str(HOST), "sitl", "--views", str(VIEWS), "--planner", "frontier", "--keep", str(keep)],
        capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    files = sorted((keep / "state" / "recordings").glob("*.mcap"))
    assert len(files) == 1, files
    return files[0]


def test_every_message_decodes_in_foxgloves_schemas(recording):
    expected = {
        "/camera/depth": RawImage.DESCRIPTOR.full_name,
        "/camera/gray": RawImage.DESCRIPTOR.full_name,
        "/camera/pose": PoseInFrame.DESCRIPTOR.full_name,
        "/grid": VoxelGrid.DESCRIPTOR.full_name,
        "/planner/scene": SceneUpdate.DESCRIPTOR.full_name,
        "/setpoint": PoseInFrame.DESCRIPTOR.full_name,
        "/vehicle/pose": PoseInFrame.DESCRIPTOR.full_name,
        "/log": Log.DESCRIPTOR.full_name,
    }
    counts = {}
    with open(recording, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic in expected:
                assert schema.name == expected[channel.topic]
                assert type(decoded).DESCRIPTOR.full_name == schema.name
            else:
                assert channel.message_encoding == "json" and isinstance(decoded, dict)
            if channel.topic == "/camera/depth":
                assert decoded.encoding == "32FC1" and decoded.step == decoded.width * 4
                assert len(decoded.data) == decoded.step * decoded.height
            if channel.topic in ("/camera/pose", "/setpoint", "/vehicle/pose"):
                assert decoded.frame_id == "scene"
            if channel.topic == "/grid":
                # 20 x 20 x 20 cells of 10 bytes, Z-Y-X, with Foxglove's colour fields.
                assert decoded.row_count == decoded.column_count == 20
                assert decoded.cell_stride == 10 and len(decoded.data) == 20 * 20 * 20 * 10
                names = {f.name for f in decoded.fields}
                assert {"state", "faces", "logodds", "red", "green", "blue", "alpha"} <= names
            if channel.topic == "/planner/scene":
                assert {e.id for e in decoded.entities} == {"plan", "path"}
            if channel.topic == "/camera/capture":
                assert len(decoded["pose"]["bits"]) == 5
            if channel.topic == "/planner/plan":
                assert decoded["chosen"] is None or len(decoded["chosen"]["bits"]) == 6
    for topic in ("/camera/depth", "/camera/pose", "/camera/capture", "/grid"):
        assert counts[topic] == VIEWS, (topic, counts)
    assert counts["/planner/scene"] == counts["/planner/plan"]
    assert counts["/setpoint"] == counts["/vehicle/pose"] > 10
    # A plan per view after the first, but for a boxed-in vehicle's turns in place and the
    # approaches to a configured view that waits.
    log = (recording.parents[2] / "firmware.log").read_text()
    result = json.loads(next(l for l in log.splitlines() if l.startswith("HESTIA_RESULT "))[14:])
    assert counts["/planner/plan"] >= VIEWS - 1 - result["look_arounds"] - result["approaches"], result
    assert counts["/mavlink"] > 100, "every datagram in and out"
    hestia = meta["hestia"]
    assert "[mavlink]" in hestia["config"]
    assert int(hestia["contract_version"]) >= 1
    assert hestia["planner"] == "frontier"


def test_a_file_cut_at_a_random_byte_keeps_its_whole_chunks(recording, tmp_path):
    data = recording.read_bytes()
    rng = random.Random(13)
    for _ in range(5):
        cut = rng.randrange(len(data) // 4, len(data))
        part = tmp_path / "cut.mcap"
        part.write_bytes(data[:cut])
        depth = 0
        with open(part, "rb") as f:
            try:
                for record in StreamReader(f, skip_magic=False).records:
                    if type(record).__name__ == "Message":
                        depth += 1
            except Exception:  # the cut record: everything before it was read
                pass
        assert depth >= 1, f"no message readable from {cut} of {len(data)} bytes"
