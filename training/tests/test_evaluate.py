"""The content metrics of fisheye_distill.evaluate on hand-made arrays, and (when a built
`fisheye-depth` binary is found) agreement with `fisheye-depth eval` on a small synthetic set.
Needs NumPy and OpenCV only (run without torch: pytest --noconftest training/tests/test_evaluate.py)."""

import json
import math
import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from fisheye_distill import evaluate as ev  # noqa: E402
from fisheye_distill import prior as prior_module  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[2]


def scene(box_rows=slice(10, 30)) -> tuple[np.ndarray, np.ndarray]:
    """A 40x48 wall at 4 m (label 1) with a box face at 2 m (label 7) in columns 12..31 (by
    default rows 10..29), and an invalid top-left corner."""
    gt = np.full((40, 48), 4.0, np.float32)
    labels = np.ones((40, 48), np.uint16)
    gt[box_rows, 12:32] = 2.0
    labels[box_rows, 12:32] = 7
    gt[:3, :3] = np.nan
    labels[:3, :3] = 0
    return gt, labels


def scaled(gt, pred):
    out = ev.scale_prediction(gt, pred, 20.0)
    assert out is not None
    return out[0]


def test_perfect_prediction_scores_zero_and_finds_every_edge():
    # A pillar from the top to the bottom row: straight edges, no corner.
    gt, labels = scene(slice(None))
    s = scaled(gt, 0.5 * gt)
    assert ev.errors(gt, s)["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    content = ev.content_metrics(gt, s, labels)
    assert content["classes"] == pytest.approx({"room": 0.0, "furniture": 0.0})
    assert content["bands"] == pytest.approx({"mid": 0.0, "far": 0.0})
    edges = content["edges"]
    assert edges["completeness_px"] == pytest.approx(0.0, abs=1e-9)
    assert edges["recall"] == 1.0
    assert edges["accuracy_px"] == pytest.approx(0.0, abs=1e-9)
    # Both sides of both pillar edges.
    assert ev.true_edges(gt, labels, np.isfinite(s)).sum() == 4 * 40


def test_perfect_box_misses_only_the_pixels_beside_inside_corners():
    # At an inside corner the diagonal magnitude (sqrt 2 x the jump) suppresses the outside
    # pixel next to it (non-maximum suppression along its own axis): 8 of the 156 true edge
    # pixels (76 inside the box outline, 80 outside) are 1 px from a predicted edge.
    gt, labels = scene()
    edges = ev.edge_scores(gt, scaled(gt, gt), labels)
    assert edges["recall"] == 1.0
    assert edges["completeness_px"] == pytest.approx(8 / 156)
    assert edges["accuracy_px"] == pytest.approx(0.0, abs=1e-9)


def test_constant_prediction_recalls_no_edge():
    gt, labels = scene()
    s = scaled(gt, np.ones_like(gt))
    edges = ev.edge_scores(gt, s, labels)
    assert edges["recall"] == 0.0
    assert edges["completeness_px"] == ev.EDGE_CAP_PX
    assert math.isnan(edges["accuracy_px"])
    # median(gt) = 4: the wall is exact, the box (2 m predicted 4 m) has abs_rel 1.
    classes = ev.region_abs_rel(gt, s, ev.class_masks(labels))
    assert classes == pytest.approx({"room": 0.0, "furniture": 1.0})


def test_shifted_edge_is_found_at_its_distance():
    gt, labels = scene()
    pred = np.roll(gt, 3, axis=1)  # the box drawn 3 px to the right
    pred[:3, :3] = 4.0
    edges = ev.edge_scores(gt, scaled(gt, pred), labels)
    assert 0 < edges["recall"] < 1
    assert 0 < edges["completeness_px"] <= 3.0
    assert 0 < edges["accuracy_px"] <= 3.0


def test_labels_below_the_edge_threshold_or_same_label_are_no_edges():
    gt, labels = scene()
    gt[10:30, 12:32] = 3.8  # a 5 % step
    assert not ev.true_edges(gt, labels, np.isfinite(gt)).any()
    gt[10:30, 12:32] = 2.0
    labels[:] = 1  # one label: a depth step alone is not a surface boundary
    assert not ev.true_edges(gt, labels, np.isfinite(gt)).any()


def test_classes_and_bands_follow_the_label_scheme():
    labels = np.array([[0, 1, 6, 7, 39999, 40000, 59999, 60000, 65535]], np.uint16)
    masks = ev.class_masks(labels)
    assert masks["room"].tolist() == [[False, True, True, False, False, True, True, False, False]]
    assert masks["furniture"].tolist() == [[False, False, False, True, True] + [False] * 4]
    assert masks["body"].tolist() == [[False] * 7 + [True, True]]
    gt = np.array([0.5, 0.999, 1.0, 3.0, 3.001, np.nan])
    bands = ev.band_masks(gt)
    assert bands["near"].tolist() == [True, True, False, False, False, False]
    assert bands["mid"].tolist() == [False, False, True, True, False, False]
    assert bands["far"].tolist() == [False, False, False, False, True, False]


def test_a_region_needs_enough_pixels():
    gt = np.full((10, 10), 2.0)
    gt[0, :5] = 0.5  # 5 near pixels: too few
    bands = ev.region_abs_rel(gt, gt.copy(), ev.band_masks(gt))
    assert set(bands) == set()  # 95 mid pixels: too few as well
    gt = np.full((20, 20), 2.0)
    assert set(ev.region_abs_rel(gt, gt.copy(), ev.band_masks(gt))) == {"mid"}


def test_distance_transform_is_exact():
    rng = np.random.default_rng(0)
    mask = rng.random((17, 23)) < 0.03
    got = ev.distance_to(mask)
    ys, xs = np.nonzero(mask)
    v, u = np.mgrid[0:17, 0:23]
    brute = np.sqrt((v[..., None] - ys) ** 2 + (u[..., None] - xs) ** 2).min(-1)
    np.testing.assert_allclose(got, brute, rtol=1e-6, atol=1e-6)


def test_geometry_skips_body_parts():
    gt, labels = scene()
    labels[labels == 7] = 60000
    rays = np.dstack([np.zeros_like(gt), np.zeros_like(gt), np.ones_like(gt)])
    v, u = np.mgrid[0:40, 0:48]
    rays[..., 0], rays[..., 1] = (u - 24) / 30.0, (v - 20) / 30.0
    bent = gt * (1 + 0.2 * np.sin(u / 3.0))
    geo = ev.geometry_metrics(np.where(labels == 60000, bent, gt), gt, labels, rays)
    assert geo["flatness"] == pytest.approx([0.0], abs=1e-6)  # the wall only


def test_prior_is_the_median_of_normalised_depth(tmp_path):
    files = []
    for i, scale in enumerate([1.0, 2.0, 3.0]):
        gt = np.full((4, 5), 2.0 * scale, np.float32)
        gt[0, 0] = 4.0 * scale * (1 + 0.1 * i)
        gt[3, 4] = np.nan
        files.append(tmp_path / f"{i}.npy")
        np.save(files[-1], gt)
    prior = prior_module.build_prior(files)
    assert prior.dtype == np.float32 and prior.shape == (4, 5)
    assert np.isnan(prior[3, 4])
    assert prior[1, 1] == pytest.approx(1.0)
    assert prior[0, 0] == pytest.approx(2.2)


def _binary() -> pathlib.Path | None:
    candidates = [os.environ.get("FISHEYE_DEPTH_BIN", "")]
    target = os.environ.get("CARGO_TARGET_DIR", str(REPO / "target"))
    candidates += [f"{target}/release/fisheye-depth", f"{target}/debug/fisheye-depth",
                   os.path.expanduser("~/.cache/fisheye-depth/target/release/fisheye-depth")]
    for c in candidates:
        if c and os.access(c, os.X_OK):
            return pathlib.Path(c)
    return None


@pytest.mark.skipif(_binary() is None, reason="no built fisheye-depth binary")
def test_python_and_rust_agree(tmp_path):
    binary = _binary()
    data = tmp_path / "seq"
    subprocess.run([str(binary), "synth", "--out", str(data), "--frames", "4", "--seed", "3"],
                   check=True, capture_output=True)
    if not (data / "mav0/cam0/teacher").is_dir():
        pytest.skip("synth wrote no teacher maps")

    def predict(image, cam, stem, gt):
        return ev.teacher_pseudo_depth(np.load(cam / "teacher" / f"{stem}.npy"))

    pred = tmp_path / "pred"
    py = ev.evaluate([data], predict, 1, 20.0, pred_out=pred)
    out = tmp_path / "rust.json"
    # The NumPy evaluator scores z-depth on every pixel with 0 < gt (docs/eval.md).
    run = subprocess.run([str(binary), "eval", "--pred", str(pred / "seq"), "--gt", str(data),
                          "--depth-kind", "z", "--max-angle-deg", "180", "--min-depth", "0",
                          "--json", str(out)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    rs = json.loads(out.read_text())
    if "edges" not in rs:
        pytest.skip("this binary predates the content metrics")
    for key in ("abs_rel", "rmse", "a1", "images"):
        assert py[key] == pytest.approx(rs[key], rel=1e-6, abs=1e-9), key
    for group in ("classes", "bands"):
        for name, value in py[group].items():
            assert value["images"] == rs[group][name]["images"], (group, name)
            if value["images"]:
                assert value["abs_rel"] == pytest.approx(rs[group][name]["abs_rel"], rel=1e-6)
    assert py["edges"]["images"] == rs["edges"]["images"]
    for key in ("completeness_px", "accuracy_px", "recall"):
        if py["edges"]["images"]:
            assert py["edges"][key] == pytest.approx(rs["edges"][key], rel=1e-5, abs=1e-6), key
    assert shutil.which("true") is not None
