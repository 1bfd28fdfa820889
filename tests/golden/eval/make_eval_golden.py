#!/usr/bin/env python3
"""Regenerates the evaluation golden under tests/golden/eval/: two tiny hand-made datasets in the
layout `synth` writes (gt-normal/, gt-low-light/), prediction folders in the layout `infer` writes
(pred-normal/depth/, pred-low-light/depth/), and expected.json, the scores of a plain NumPy
reference of the same definitions as crates/fisheye-depth/src/eval.

Run from the repository root with a Python that has numpy and opencv-python-headless:

    python tests/golden/eval/make_eval_golden.py

Definitions (Monodepth2's evaluate_depth.py, in float64):
  - evaluated pixels: 0 < gt <= max_depth and a finite prediction;
  - ratio = median(gt) / median(pred) over them (NumPy's median); pred * ratio clamped to
    [1e-3, max_depth];
  - abs_rel, sq_rel, rmse, rmse_log, a1/a2/a3 (max(gt/pred, pred/gt) < 1.25, 1.25^2, 1.25^3) per
    image, then the mean over images; scale_ratio_median and scale_ratio_std = std(ratios / median);
  - geometry: points = depth * (x/z, y/z, 1) per labelled surface with at least min_surface_pixels
    evaluated pixels; plane through the centroid with the normal along the eigenvector of the
    smallest eigenvalue of the covariance; flatness = RMS point-to-plane distance / mean depth,
    mean over surfaces per image; wall-floor angle error = |angle(pred wall, pred floor) -
    angle(gt wall, gt floor)| in degrees (normals unsigned, 0..90), mean over walls (labels 1..4,
    floor 5) per image; both then averaged over the images that have them.

  - content (classes, bands, edges): the functions of training/fisheye_distill/evaluate.py,
    the training side's NumPy evaluator, which must agree with crates/fisheye-depth/src/eval/content.rs (run with
    the training venv, or any Python with numpy and opencv-python-headless); the golden uses
    small pixel minimums (MIN_REGION_PIXELS, MIN_EDGE_PIXELS) so that 8x6 images qualify.

The camera is an 8x6 equidistant Kannala-Brandt camera (k1..k4 = 0), whose z = 1 rays are
(mx, my) tan(theta) / theta with theta = |(mx, my)|, computed here in closed form.
"""

import json
import math
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np

OUT = Path(__file__).resolve().parent
sys.path.insert(0, str(OUT.parents[2] / "training"))
from fisheye_distill import evaluate as reference  # noqa: E402
WIDTH, HEIGHT = 8, 6
FX = FY = 4.0
CX, CY = 3.5, 2.5
MAX_DEPTH = 20.0
MIN_SURFACE_PIXELS = 6
MIN_REGION_PIXELS = 4
MIN_EDGE_PIXELS = 4
MIN_DEPTH = 1e-3
FLOOR, WALLS = 5, (1, 2, 3, 4)


def z_plane_rays():
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float64)
    mx, my = (u - CX) / FX, (v - CY) / FY
    theta = np.hypot(mx, my)
    scale = np.where(theta > 0, np.tan(theta) / np.where(theta > 0, theta, 1), 1.0)
    return np.stack([mx * scale, my * scale, np.ones_like(mx)], axis=-1)


RAYS = z_plane_rays()


def room():
    """z-depth and labels of a corner: a wall ahead at z = 3 (label 2), a wall on the left at
    x = -2 (label 1) and the floor 1 m below the camera, y = 1 (label 5; y points down)."""
    rx, ry = RAYS[..., 0], RAYS[..., 1]
    with np.errstate(divide="ignore"):
        candidates = np.stack(
            [
                np.full((HEIGHT, WIDTH), 3.0),
                np.where(rx < 0, -2.0 / rx, np.inf),
                np.where(ry > 0, 1.0 / ry, np.inf),
            ]
        )
    nearest = np.argmin(candidates, axis=0)
    depth = np.take_along_axis(candidates, nearest[None], axis=0)[0]
    labels = np.array([2, 1, 5], dtype=np.uint16)[nearest]
    return depth, labels


def median_scale(pred, gt):
    mask = np.isfinite(pred) & (gt > 0) & (gt <= MAX_DEPTH)
    if not mask.any():
        return None
    ratio = np.median(gt[mask]) / np.median(pred[mask])
    if not (np.median(pred[mask]) > 0 and np.isfinite(ratio)):
        return None
    scaled = np.full(gt.shape, np.nan)
    scaled[mask] = np.clip(pred[mask] * ratio, MIN_DEPTH, MAX_DEPTH)
    return ratio, scaled, mask


def compute_errors(gt, pred):
    thresh = np.maximum(gt / pred, pred / gt)
    return {
        "abs_rel": float(np.mean(np.abs(gt - pred) / gt)),
        "sq_rel": float(np.mean((gt - pred) ** 2 / gt)),
        "rmse": float(np.sqrt(np.mean((gt - pred) ** 2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(gt) - np.log(pred)) ** 2))),
        "a1": float(np.mean(thresh < 1.25)),
        "a2": float(np.mean(thresh < 1.25**2)),
        "a3": float(np.mean(thresh < 1.25**3)),
    }


def fit_plane(points):
    centroid = points.mean(axis=0)
    centred = points - centroid
    covariance = centred.T @ centred / len(points)
    _, vectors = np.linalg.eigh(covariance)
    normal = vectors[:, 0]
    return normal, float(np.sqrt(np.mean((centred @ normal) ** 2)))


def angle_deg(a, b):
    return math.degrees(math.acos(min(abs(float(a @ b)), 1.0)))


def geometry(scaled, gt, labels):
    flatness, fits = [], {}
    # Body parts (labels >= 60000) are not planar and get no plane.
    for label in sorted(set(labels[np.isfinite(scaled)].tolist()) - {0}):
        if label >= reference.BODY_FIRST_LABEL:
            continue
        mask = (labels == label) & np.isfinite(scaled)
        if mask.sum() < max(MIN_SURFACE_PIXELS, 3):
            continue
        pred_normal, pred_rms = fit_plane(RAYS[mask] * scaled[mask][:, None])
        gt_normal, _ = fit_plane(RAYS[mask] * gt[mask][:, None])
        flatness.append(pred_rms / scaled[mask].mean())
        fits[label] = (pred_normal, gt_normal)
    errors = []
    if FLOOR in fits:
        for wall in WALLS:
            if wall in fits:
                predicted = angle_deg(fits[wall][0], fits[FLOOR][0])
                truth = angle_deg(fits[wall][1], fits[FLOOR][1])
                errors.append(abs(predicted - truth))
    mean = lambda values: float(np.mean(values)) if values else None
    return mean(flatness), mean(errors)


def frames():
    """(sequence, timestamp_ns, gt, labels, pred or None), hand-made."""
    depth, labels = room()
    rng = np.random.default_rng(8)
    result = []

    # normal 0: the truth at half scale; one prediction NaN (left out).
    pred = 0.5 * depth
    pred[3, 4] = np.nan
    result.append(("normal", 0, depth, labels, pred))

    # normal 1: noisy with invalid ground truth (0, NaN, beyond max-depth, label 0) and
    # predictions that the clamp catches (negative, huge).
    gt = depth.copy()
    gt_labels = labels.copy()
    gt[0, 0], gt[0, 1], gt[0, 2] = 0.0, np.nan, 25.0
    gt_labels[0, 0:3] = 0
    pred = 2.0 * depth * np.exp(rng.normal(0.0, 0.15, depth.shape))
    pred[1, 1], pred[1, 2], pred[2, 6] = -1.0, 1e6, np.inf
    result.append(("normal", 33333333, gt, gt_labels, pred))

    # normal 2: no valid ground truth at all: skipped.
    result.append(("normal", 66666666, np.zeros_like(depth), np.zeros_like(labels), depth.copy()))

    # low-light 0: bent walls, floor tilted: pred depth grows with the column (a crease).
    columns = np.arange(WIDTH, dtype=np.float64)[None, :]
    rows = np.arange(HEIGHT, dtype=np.float64)[:, None]
    pred = depth * (1.0 + 0.08 * np.abs(columns - 3.5)) * (1.0 + 0.05 * rows)
    result.append(("low-light", 0, depth, labels, pred))

    # low-light 1: ground truth without a prediction (counted as unpaired).
    result.append(("low-light", 33333333, depth, labels, None))

    # low-light 2: a box face (label 7) at 1.5 m and a hand (label 60000, not planar) at 0.8 m
    # in front of the corner; the prediction draws the box one column too far right and bends
    # the hand.
    gt, gt_labels = depth.copy(), labels.copy()
    gt[1:4, 2:5], gt_labels[1:4, 2:5] = 1.5, 7
    gt[4:6, 5:7], gt_labels[4:6, 5:7] = 0.8, 60000
    pred = depth.copy()
    pred[1:4, 3:6] = 1.5
    pred[4:6, 5:7] = [[0.7, 0.9], [0.8, 1.0]]
    result.append(("low-light", 66666666, gt, gt_labels, pred))
    return result


def sensor_yaml():
    return (
        "# General sensor definitions.\nsensor_type: camera\ncomment: evaluation golden camera\n\n"
        "T_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0,\n         0.0, 1.0, 0.0, 0.0,\n"
        "         0.0, 0.0, 1.0, 0.0,\n         0.0, 0.0, 0.0, 1.0]\n\n"
        f"rate_hz: 30\nresolution: [{WIDTH}, {HEIGHT}]\ncamera_model: pinhole\n"
        f"intrinsics: [{FX}, {FY}, {CX}, {CY}]\ndistortion_model: equidistant\n"
        "distortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n"
    )


def summary(images):
    metrics = {k: float(np.mean([i[k] for i in images])) for k in compute_errors(np.ones(1), np.ones(1))}
    ratios = np.array([i["scale_ratio"] for i in images])
    med = float(np.median(ratios))
    flat = [i["flatness_rel"] for i in images if i["flatness_rel"] is not None]
    angle = [i["wall_floor_angle_error_deg"] for i in images if i["wall_floor_angle_error_deg"] is not None]
    return {
        **metrics,
        "images": len(images),
        "scale_ratio_median": med,
        "scale_ratio_std": float(np.std(ratios / med)),
        "coverage": float(np.mean([i["coverage"] for i in images])),
        "flatness_rel": float(np.mean(flat)) if flat else None,
        "flatness_images": len(flat),
        "wall_floor_angle_error_deg": float(np.mean(angle)) if angle else None,
        "wall_floor_angle_images": len(angle),
        "classes": regions(images, "classes", ("room", "furniture", "body")),
        "bands": regions(images, "bands", ("near", "mid", "far")),
        "edges": edge_summary(images),
    }


def mean_or_none(values):
    return float(np.mean(values)) if values else None


def regions(images, key, names):
    out = {}
    for name in names:
        values = [i[key][name] for i in images if name in i[key]]
        out[name] = {"abs_rel": mean_or_none(values), "images": len(values)}
    return out


def edge_summary(images):
    edges = [i["edges"] for i in images if i["edges"] is not None]
    accuracy = [e["accuracy_px"] for e in edges if math.isfinite(e["accuracy_px"])]
    return {
        "completeness_px": mean_or_none([e["completeness_px"] for e in edges]),
        "accuracy_px": mean_or_none(accuracy),
        "recall": mean_or_none([e["recall"] for e in edges]),
        "images": len(edges),
        "accuracy_images": len(accuracy),
    }


def main():
    for old in OUT.iterdir():
        if old.is_dir():
            shutil.rmtree(old)
    per_image, skipped, unpaired = [], 0, 0
    for sequence, timestamp, gt, labels, pred in frames():
        gt_dir = OUT / f"gt-{sequence}"
        cam = gt_dir / "mav0" / "cam0"
        for sub in ("depth", "labels"):
            (cam / sub).mkdir(parents=True, exist_ok=True)
        (gt_dir / "dataset.toml").write_text(f'condition = "{sequence}"\nframes = 2\n')
        (cam / "sensor.yaml").write_text(sensor_yaml())
        gt32 = gt.astype(np.float32)
        np.save(cam / "depth" / f"{timestamp}.npy", gt32)
        cv2.imwrite(str(cam / "labels" / f"{timestamp}.png"), labels.astype(np.uint16))
        if pred is None:
            unpaired += 1
            continue
        pred32 = pred.astype(np.float32)
        pred_dir = OUT / f"pred-{sequence}" / "depth"
        pred_dir.mkdir(parents=True, exist_ok=True)
        np.save(pred_dir / f"{timestamp}.npy", pred32)
        # The reference reads back exactly the float32 values the files hold.
        gt64, pred64 = gt32.astype(np.float64), pred32.astype(np.float64)
        scaled = median_scale(pred64, gt64)
        if scaled is None:
            skipped += 1
            continue
        ratio, depth_scaled, mask = scaled
        errors = compute_errors(gt64[mask], depth_scaled[mask])
        flatness, angle = geometry(depth_scaled, gt64, labels)
        content = reference.content_metrics(gt64, depth_scaled, labels, MIN_REGION_PIXELS,
                                            MIN_EDGE_PIXELS)
        per_image.append(
            {
                "sequence": sequence,
                "timestamp_ns": timestamp,
                **errors,
                "scale_ratio": float(ratio),
                "valid_pixels": int(mask.sum()),
                # Evaluated over scorable ground truth (0 < gt <= max depth).
                "coverage": float(mask.sum() / ((gt64 > 0) & (gt64 <= MAX_DEPTH)).sum()),
                "flatness_rel": flatness,
                "wall_floor_angle_error_deg": angle,
                "classes": content["classes"],
                "bands": content["bands"],
                "edges": content["edges"],
            }
        )
    expected = {
        "generator": f"make_eval_golden.py, numpy {np.__version__}, opencv {cv2.__version__}, "
        f"Python {sys.version.split()[0]}",
        "max_depth": MAX_DEPTH,
        "min_surface_pixels": MIN_SURFACE_PIXELS,
        "min_region_pixels": MIN_REGION_PIXELS,
        "min_edge_pixels": MIN_EDGE_PIXELS,
        "report": {
            **summary(per_image),
            # z-depth on every pixel with 0 < gt: `eval --depth-kind z --max-angle-deg 180
            # --min-depth 0` (the default scores range).
            "scaling": "median",
            "depth_kind": "z",
            "max_angle_deg": 180.0,
            "min_depth": 0.0,
            "max_depth": MAX_DEPTH,
            "min_surface_pixels": MIN_SURFACE_PIXELS,
            "min_region_pixels": MIN_REGION_PIXELS,
            "min_edge_pixels": MIN_EDGE_PIXELS,
            "conditions": {
                name: summary([i for i in per_image if i["sequence"] == name])
                for name in ("low-light", "normal")
            },
            "sequences": {
                f"gt-{name}": {
                    "abs_rel": float(np.mean(v := [i["abs_rel"] for i in per_image
                                                   if i["sequence"] == name])),
                    "images": len(v),
                }
                for name in ("low-light", "normal")
            },
            "skipped_images": skipped,
            "unpaired_ground_truth": unpaired,
        },
        "per_image": [{k: v for k, v in i.items() if k not in ("classes", "bands", "edges")}
                      for i in per_image],
    }
    (OUT / "expected.json").write_text(json.dumps(expected, indent=1) + "\n")


if __name__ == "__main__":
    main()
