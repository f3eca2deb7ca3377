"""The exported policy is a standard ONNX file: onnx.checker accepts it and onnxruntime
computes what burn (the trainer) and tract (the vehicle) compute."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest

BIN = Path(os.environ.get("HESTIA_BIN_DIR", "target/debug")) / "hestia"
TOL = 1e-4


def export(tmp_path, *extra):
    model = tmp_path / "policy.onnx"
    golden = tmp_path / "golden.json"
    subprocess.run(
        [str(BIN), "export", "--out", str(model), "--golden", str(golden), *extra],
        check=True,
        capture_output=True,
        timeout=300,
    )
    return model, json.loads(golden.read_text())


def inputs(doc):
    return {
        name: np.asarray(v["data"], dtype=np.float32).reshape(v["shape"])
        for name, v in doc["inputs"].items()
    }


@pytest.fixture(scope="module", params=[["--tiny"], []], ids=["tiny", "default"])
def exported(request, tmp_path_factory):
    if not BIN.exists():
        pytest.fail(f"{BIN} not built (set HESTIA_BIN_DIR)")
    return export(tmp_path_factory.mktemp("onnx"), *request.param)


def test_checker_accepts_and_metadata_present(exported):
    path, _ = exported
    m = onnx.load(str(path))
    onnx.checker.check_model(m, full_check=True)
    meta = {p.key: p.value for p in m.metadata_props}
    for key in ("contract_version", "grid_size", "image_size", "algorithm", "data", "steps", "date", "config"):
        assert f"hestia.{key}" in meta, key
    assert m.opset_import[0].version >= 16
    names = [i.name for i in m.graph.input]
    assert names == ["grid", "image", "pose", "candidates"]
    assert [o.name for o in m.graph.output] == ["look_at", "scores"]
    assert any(n.op_type == "GridSample" for n in m.graph.node)
    assert not any(n.op_type == "BatchNormalization" for n in m.graph.node), "BN must be folded"


def test_onnxruntime_matches_burn_and_tract(exported):
    path, doc = exported
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    look, scores = sess.run(["look_at", "scores"], inputs(doc))
    for ref in ("burn", "tract"):
        np.testing.assert_allclose(look.ravel(), doc[ref]["look_at"], atol=TOL, rtol=0)
        np.testing.assert_allclose(scores.ravel(), doc[ref]["scores"], atol=TOL, rtol=0)
    assert np.all((look >= 0) & (look <= 1)) and scores.shape == (1, 96)
    assert np.ptp(scores) > 0, "scores differ between candidates"


def test_onnxruntime_output_depends_on_inputs(exported):
    """Guards against a graph whose outputs ignore the grid (e.g. a broken sampling path)."""
    path, doc = exported
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    x = inputs(doc)
    base = sess.run(["look_at"], x)[0]
    x["grid"] = np.ascontiguousarray(x["grid"][:, :, ::-1])
    flipped = sess.run(["look_at"], x)[0]
    assert np.max(np.abs(base - flipped)) > 1e-6


def test_scores_follow_their_candidate_rows(exported):
    """Each score reads its own row: permuting the rows permutes the scores."""
    path, doc = exported
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    x = inputs(doc)
    base = sess.run(["scores"], x)[0].ravel()
    perm = np.random.default_rng(0).permutation(x["candidates"].shape[1])
    x["candidates"] = np.ascontiguousarray(x["candidates"][:, perm])
    moved = sess.run(["scores"], x)[0].ravel()
    np.testing.assert_allclose(moved, base[perm], atol=TOL, rtol=0)
