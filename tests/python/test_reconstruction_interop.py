"""`hestia reconstruct`, read by independent tools: the PLY files in `plyfile` and
`trimesh`, the COLMAP model in `pycolmap`, `transforms.json` under nerfstudio's camera
convention, and our TSDF mesh against Open3D's own TSDF fused from the same frames and
poses. A recording cut as `kill -9` leaves it, and one with a corrupt frame, still
reconstruct. Everything the checks compare against is read from the recording with the
Python `mcap` reader, and the poses rebuilt here from their recorded yaw and pitch, so
no convention is taken from the code under test.

Real processes: `hestia sitl --record --reconstruct` (vehicle and firmware on loopback,
the companion's own end-of-mission cloud on), then `hestia reconstruct`.
"""

import json
import math
import struct
import subprocess

import numpy as np
import pytest
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from hestia_procs import HOST

VIEWS = 4
SCENE_MIN = np.array([-10.0, -10.0, 0.0])
SCENE_MAX = np.array([10.0, 10.0, 20.0])


def run(*args, timeout=300):
    out = subprocess.run([str(HOST), *map(str, args)], capture_output=True, text=True, timeout=timeout)
    return out


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """A SITL mission over a procedural object, recorded, with the companion's cloud on."""
    root = tmp_path_factory.mktemp("flight")
    rec, onboard = root / "rec", root / "sitl-reconstruction"
    out = run("sitl", "--views", VIEWS, "--planner", "frontier", "--scene", "procedural:object:3",
              "--record", rec, "--keep", root / "keep", "--reconstruct", onboard,
              "--firmware-toml=[recorder]", "--firmware-toml=cloud = true")
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    files = sorted(rec.glob("*.mcap"))
    assert len(files) == 1, files
    return {"root": root, "recording": files[0], "onboard": onboard, "sitl_stdout": out.stdout}


def bits_to_floats(bits):
    return [struct.unpack("<f", struct.pack("<I", b))[0] for b in bits]


@pytest.fixture(scope="module")
def captures(flight):
    """Per capture, in order: the pose from its exact bits, the depth frame, the camera."""
    poses, depths = [], []
    config = None
    with open(flight["recording"], "rb") as f:
        reader = make_reader(f)
        config = {m.name: m.metadata for m in reader.iter_metadata()}["hestia"]["config"]
        for _, channel, message in reader.iter_messages(topics=["/camera/capture", "/camera/depth"]):
            if channel.topic == "/camera/capture":
                x, y, z, yaw, pitch = bits_to_floats(json.loads(message.data)["pose"]["bits"])
                poses.append((np.array([x, y, z]), yaw, pitch))
            else:
                img = RawImage()
                img.ParseFromString(message.data)
                assert img.encoding == "32FC1"
                depths.append(np.frombuffer(img.data, dtype="<f4").reshape(img.height, img.width))
    assert len(poses) == len(depths) == VIEWS
    import tomllib

    # The recorded config's camera, else the firmware's documented default (sitl.toml).
    default = {"width": 300, "height": 300, "fx": 172.5, "fy": 172.5, "cx": 150.0, "cy": 150.0,
               "min_range": 0.1, "max_range": 60.0}
    cam = {**default, **tomllib.loads(config)["camera"].get("intrinsics", {})}
    assert depths[0].shape == (cam["height"], cam["width"])
    return {"poses": poses, "depths": depths, "k": cam}


@pytest.fixture(scope="module")
def result(flight, tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("reconstruction")
    out = run("reconstruct", flight["recording"], "--out", out_dir, "--png")
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    summary = json.loads((out_dir / "summary.json").read_text())
    return {"dir": out_dir, "summary": summary, "stdout": out.stdout}


def camera_to_world(yaw, pitch):
    """Our optical frame (x right, y down, z forward) in the world, as columns, from the
    recorded angles: forward from yaw and pitch (positive down), right level."""
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    forward = np.array([cp * cy, cp * sy, -sp])
    right = np.array([sy, -cy, 0.0])
    down = np.cross(forward, right)
    return np.column_stack([right, down, forward])


def test_ply_files_load_in_plyfile_and_trimesh(flight, result):
    import plyfile
    import trimesh

    s = result["summary"]
    assert s["frames_used"] == VIEWS and s["frames_skipped"] == 0
    cloud = plyfile.PlyData.read(str(result["dir"] / "cloud.ply"))
    v = cloud["vertex"]
    assert len(v) == s["points"] > 10_000
    names = {p.name for p in v.properties}
    assert {"x", "y", "z", "nx", "ny", "nz", "red", "green", "blue"} <= names
    xyz = np.column_stack([v["x"], v["y"], v["z"]])
    assert (xyz >= SCENE_MIN - 0.051).all() and (xyz <= SCENE_MAX + 0.051).all()
    n = np.column_stack([v["nx"], v["ny"], v["nz"]])
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-3)
    # The object stands above the ground: some of the cloud is well off it.
    assert (xyz[:, 2] > 0.3).sum() > 1000

    mesh = trimesh.load(str(result["dir"] / "mesh.ply"), process=False)
    assert len(mesh.vertices) == s["mesh_vertices"] > 1000
    assert len(mesh.faces) == s["mesh_triangles"] > 1000
    assert (mesh.bounds[0] >= SCENE_MIN - 0.051).all() and (mesh.bounds[1] <= SCENE_MAX + 0.051).all()
    assert mesh.bounds[1][2] > 0.3, "the object's mesh, not only the ground"
    plain = plyfile.PlyData.read(str(result["dir"] / "mesh.ply"))
    assert len(plain["face"]) == s["mesh_triangles"]
    for side in ("south", "east", "top"):
        assert (result["dir"] / f"mesh-{side}.png").stat().st_size > 1000

    # The companion's own cloud, written beside the recording at mission end.
    onboard = sorted(flight["recording"].parent.glob("*.cloud.ply"))
    assert len(onboard) == 1, onboard
    ov = plyfile.PlyData.read(str(onboard[0]))["vertex"]
    assert len(ov) > 10_000
    assert abs(len(ov) - s["points"]) <= 0.02 * s["points"], "the same frames, the same voxels"
    # `hestia sitl --reconstruct` made the same reconstruction.
    again = json.loads((flight["onboard"] / "summary.json").read_text())
    assert (again["points"], again["mesh_triangles"]) == (s["points"], s["mesh_triangles"])


def test_pycolmap_reads_the_model_with_the_recorded_poses(result, captures):
    import pycolmap

    rec = pycolmap.Reconstruction(str(result["dir"] / "colmap"))
    assert rec.num_images() == VIEWS
    assert rec.num_points3D() == result["summary"]["points"]
    (camera,) = rec.cameras.values()
    k = captures["k"]
    assert camera.model.name == "PINHOLE" and (camera.width, camera.height) == (k["width"], k["height"])
    assert np.allclose(camera.params, [k["fx"], k["fy"], k["cx"], k["cy"]])
    images = sorted(rec.images.values(), key=lambda i: i.name)
    for image, (position, yaw, pitch) in zip(images, captures["poses"]):
        assert np.abs(image.projection_center() - position).max() < 1e-5, image.name
        forward = camera_to_world(yaw, pitch)[:, 2]
        assert np.abs(image.viewing_direction() - forward).max() < 1e-5, image.name
        assert (result["dir"] / "images" / image.name).exists()
        assert (result["dir"] / "depth" / image.name).exists()


def nerfstudio_project(frame, meta, p):
    """Pixel coordinates (x right, y down; pixel i spans [i, i + 1)) of world point `p`
    under nerfstudio's convention: camera-to-world with OpenGL axes, looking along -z."""
    c2w = np.array(frame["transform_matrix"])
    q = np.linalg.inv(c2w) @ np.append(p, 1.0)
    x, y, z = q[:3]
    assert z < 0, "in front of an OpenGL camera is -z"
    return np.array([meta["cx"] + meta["fl_x"] * x / -z, meta["cy"] - meta["fl_y"] * y / -z])


def nerfstudio_point(frame, meta, u, v, depth):
    """The world point nerfstudio's ray through pixel (u, v)'s centre meets at z-depth `depth`."""
    c2w = np.array(frame["transform_matrix"])
    d = np.array([(u + 0.5 - meta["cx"]) / meta["fl_x"], -(v + 0.5 - meta["cy"]) / meta["fl_y"], -1.0])
    return c2w[:3, :3] @ (d * depth) + c2w[:3, 3]


def test_transforms_json_reprojects_the_ground_where_the_depth_sees_it(result, captures):
    """Known points of the scene (the ground, z = 0, away from the object), projected by
    transforms.json, land within half a pixel of where the recorded depth frame sees them:
    the sub-pixel place where the frame's depth, backprojected, meets the point."""
    meta = json.loads((result["dir"] / "transforms.json").read_text())
    assert meta["depth_unit_scale_factor"] == 0.001
    assert (meta["w"], meta["h"]) == (captures["k"]["width"], captures["k"]["height"])
    frames = meta["frames"]
    assert len(frames) == VIEWS
    checked, tried, worst = 0, 0, 0.0
    grid = [(x, y) for x in np.arange(-9, 9.5, 1.5) for y in np.arange(-9, 9.5, 1.5) if max(abs(x), abs(y)) > 4]
    for frame, depth in zip(frames, captures["depths"]):
        h, w = depth.shape
        for gx, gy in grid:
            p = np.array([gx, gy, 0.0])
            c2w = np.array(frame["transform_matrix"])
            if (np.linalg.inv(c2w) @ np.append(p, 1.0))[2] >= -0.5:
                continue
            px = nerfstudio_project(frame, meta, p)
            u, v = int(px[0]), int(px[1])
            if not (2 <= u < w - 3 and 2 <= v < h - 3):
                continue
            near = {(a, b): depth[b, a] for a in (u, u + 1) for b in (v, v + 1)}
            if not all(np.isfinite(d) and 0.1 < d < 60 for d in near.values()):
                continue
            tried += 1
            q = {ab: nerfstudio_point(frame, meta, *ab, d) for ab, d in near.items()}
            if any(abs(x[2]) > 0.01 for x in q.values()):
                continue  # the object, not the ground, at this pixel (or a wrong convention)
            # Where the depth sees p: q(u, v) + J (du, dv) = p on the ground plane.
            jac = np.column_stack([q[(u + 1, v)][:2] - q[(u, v)][:2], q[(u, v + 1)][:2] - q[(u, v)][:2]])
            duv = np.linalg.solve(jac, p[:2] - q[(u, v)][:2])
            seen = np.array([u + 0.5, v + 0.5]) + duv
            err = np.abs(seen - px).max()
            worst = max(worst, err)
            assert err < 0.5, f"{frame['file_path']}: {p} projects to {px}, the depth sees it at {seen}"
            checked += 1
    assert checked >= 10 and checked >= tried / 2, \
        f"{checked} of {tried} ground points in view are on the ground where transforms.json puts them"
    print(f"transforms.json: {checked} ground points, worst {worst:.3f} px")


def world_to_camera(position, yaw, pitch):
    r = camera_to_world(yaw, pitch)
    m = np.eye(4)
    m[:3, :3] = r.T
    m[:3, 3] = -r.T @ position
    return m


def test_open3d_tsdf_of_the_same_frames_gives_the_same_mesh(result, captures):
    """Open3D's own TSDF (the tensor `VoxelBlockGrid`, with our voxel and truncation)
    fused from the recorded frames at poses built here gives our mesh, within 1 cm."""
    import open3d as o3d
    k = captures["k"]
    s = result["summary"]
    cpu = o3d.core.Device("CPU:0")
    f32 = o3d.core.float32
    # A colour attribute too: Open3D 0.20 fails to extract a mesh from a grid without one.
    grid = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight", "color"), attr_dtypes=(f32, f32, f32), attr_channels=((1), (1), (3)),
        voxel_size=s["tsdf_voxel_m"], block_resolution=8, block_count=40000, device=cpu)
    # Open3D's integration looks voxels up in pixel floor(fx x / z + cx), as ours: cx as is.
    intrinsic = o3d.core.Tensor([[k["fx"], 0, k["cx"]], [0, k["fy"], k["cy"]], [0, 0, 1]],
                                o3d.core.float64)
    trunc_voxels = s["trunc_m"] / s["tsdf_voxel_m"]
    for (position, yaw, pitch), depth in zip(captures["poses"], captures["depths"]):
        d = np.where(np.isfinite(depth) & (depth >= k["min_range"]) & (depth <= k["max_range"]), depth, 0.0)
        d = o3d.t.geometry.Image(o3d.core.Tensor(np.ascontiguousarray(d, dtype=np.float32)))
        colour = o3d.t.geometry.Image(o3d.core.Tensor(np.full((*depth.shape, 3), 0.5, dtype=np.float32)))
        extrinsic = o3d.core.Tensor(world_to_camera(position, yaw, pitch))
        blocks = grid.compute_unique_block_coordinates(d, intrinsic, extrinsic, 1.0, k["max_range"], trunc_voxels)
        grid.integrate(blocks, d, colour, intrinsic, intrinsic, extrinsic, 1.0, k["max_range"], trunc_voxels)
    # Every voxel seen once or more, as ours (Open3D's default asks for three frames).
    theirs = grid.extract_triangle_mesh(weight_threshold=0.5).to_legacy()
    ours = o3d.io.read_triangle_mesh(str(result["dir"] / "mesh.ply"))
    assert len(ours.triangles) == s["mesh_triangles"]

    def samples(mesh):
        # Surface samples (a few per voxel) of the object: above the ground, in the box.
        p = np.asarray(mesh.sample_points_uniformly(number_of_points=400_000).points)
        keep = (p[:, 2] > 0.15) & (p >= SCENE_MIN).all(axis=1) & (p <= SCENE_MAX).all(axis=1)
        return p[keep]

    def distance(points, mesh):
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
        return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()

    a, b = samples(ours), samples(theirs)
    assert len(a) > 1000 and len(b) > 1000
    ab, ba = distance(a, theirs), distance(b, ours)
    chamfer = (ab.mean() + ba.mean()) / 2
    print(f"Open3D vs ours: {len(ours.triangles)} / {len(theirs.triangles)} triangles; surface distance "
          f"ours->theirs median {np.median(ab) * 100:.2f} cm, theirs->ours {np.median(ba) * 100:.2f} cm; "
          f"mean symmetric Chamfer {chamfer * 100:.2f} cm")
    assert chamfer < 0.01, f"mean symmetric Chamfer {chamfer:.4f} m"


def readable_grids(path):
    """The captures a reader gets from `path` (their last message, the grid, read whole)."""
    n, grid = 0, None
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if type(record).__name__ == "Channel" and record.topic == "/grid":
                    grid = record.id
                if type(record).__name__ == "Message" and record.channel_id == grid:
                    n += 1
        except Exception:  # the cut record: everything before it was read
            pass
    return n


def test_a_recording_cut_by_kill_9_reconstructs_from_the_views_it_holds(flight, tmp_path):
    data = flight["recording"].read_bytes()
    cut = tmp_path / "cut.mcap"
    for share in (0.8, 0.6, 0.9):
        cut.write_bytes(data[: int(len(data) * share)])
        held = readable_grids(cut)
        if 1 <= held < VIEWS:
            break
    assert 1 <= held < VIEWS, held
    out = run("reconstruct", cut, "--out", tmp_path / "out")
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "cut off" in out.stdout, out.stdout
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["frames_used"] == held and s["truncated"], s
    assert s["mesh_triangles"] > 0


def corrupt_copy(src, dst, view):
    """`src` rewritten by the Python MCAP writer with capture `view`'s depth image cut short."""
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        summary = reader.get_summary()
        # Uncompressed: the companion's reader takes LZ4 or none, not the writer's default zstd.
        w = Writer(g, compression=CompressionType.NONE)
        w.start(profile="", library="hestia test")
        schemas = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channels = {cid: w.register_channel(c.topic, c.message_encoding, schemas.get(c.schema_id, 0), c.metadata)
                    for cid, c in summary.channels.items()}
        for m in reader.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        depth = 0
        for _, channel, m in reader.iter_messages(log_time_order=False):
            data = m.data
            if channel.topic == "/camera/depth":
                depth += 1
                if depth == view:
                    img = RawImage()
                    img.ParseFromString(data)
                    img.data = img.data[:1000]
                    data = img.SerializeToString()
            w.add_message(channels[channel.id], m.log_time, data, m.publish_time, m.sequence)
        w.finish()


def test_a_corrupt_frame_is_skipped_and_said(flight, result, tmp_path):
    bad = tmp_path / "corrupt.mcap"
    corrupt_copy(flight["recording"], bad, view=2)
    out = run("reconstruct", bad, "--out", tmp_path / "out")
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "skipped" in out.stdout and "do not describe one frame" not in out.stderr
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert (s["frames_used"], s["frames_skipped"]) == (VIEWS - 1, 1), s
    assert "depth and gray images disagree" in s["skipped"][0]
    # A folder of recordings merges: the whole one and the damaged one together.
    both = tmp_path / "both"
    both.mkdir()
    (both / "a.mcap").write_bytes(flight["recording"].read_bytes())
    (both / "b.mcap").write_bytes(bad.read_bytes())
    (both / "c.mcap").write_bytes(b"not a recording")
    out = run("reconstruct", both, "--out", tmp_path / "merged")
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    m = json.loads((tmp_path / "merged" / "summary.json").read_text())
    assert m["frames_used"] == 2 * VIEWS - 1 and len(m["recordings"]) == 2
    assert len(m["recordings_skipped"]) == 1 and "not an MCAP recording" in m["recordings_skipped"][0]
    # Alone, a file that is no recording is an error, said in one line, not a panic.
    out = run("reconstruct", both / "c.mcap", "--out", tmp_path / "none")
    assert out.returncode == 1 and "not an MCAP recording" in out.stderr and "panicked" not in out.stderr
    # The same surfaces seen again: the cloud barely grows.
    assert m["points"] < 1.2 * result["summary"]["points"]
