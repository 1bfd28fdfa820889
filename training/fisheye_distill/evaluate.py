"""Held-out evaluation in NumPy: Monodepth2's depth metrics plus the planar geometry metrics, as
`fisheye-depth eval` defines them (the Rust command is the reference; this module lets the
training side score runs without it, and writes predictions in `infer`'s layout so that the
Rust command can score the same predictions).

  python -m fisheye_distill.evaluate --model student.onnx --data 'data/test/*' --json out.json
  python -m fisheye_distill.evaluate --teacher lstsq --data 'data/test/*' --json teacher.json

The model runs at 640x384 through onnxruntime exactly as the service feeds it: the 8-bit frame
resized to the network size (bilinear, half-pixel centres), gray replicated to 3 channels, and
the sigmoid output resized back to the sensor size before D = 1 / (a s + b).

Metrics, per image on pixels with 0 < gt <= max_depth: the prediction median-scaled
(median(gt) / median(pred)) and clamped to [1e-3, max_depth]; abs_rel, sq_rel, rmse, rmse_log,
a1..a3, averaged over images. Flatness: per labelled planar face with at least 200 valid
pixels, the RMS distance of the predicted points to their best-fit plane over their mean
depth, averaged over faces. Wall/floor angle: the angle between the fitted normals of each wall
and the floor, minus the ground truth's, in absolute degrees, averaged.
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import pathlib
import re
import sys

import cv2
import numpy as np

from .data import read_sensor_yaml

DISP_A = 9.99
DISP_B = 0.01
MIN_FACE_PIXELS = 200
FLOOR_LABEL = 5
WALL_LABELS = (1, 2, 3, 4)
# The label scheme of the synthetic data (docs/dataset.md): 1..=6 room faces, 7.. furniture box
# faces, STRUCTURE_FIRST_LABEL.. structural boxes (room class), BODY_FIRST_LABEL.. body parts.
STRUCTURE_FIRST_LABEL = 40000
BODY_FIRST_LABEL = 60000
MIN_DEPTH_M = 1e-3
# A class or band enters an image's scores with at least this many evaluated pixels.
MIN_REGION_PIXELS = 100
# Depth bands of the ground truth, metres: near < 1 <= mid <= 3 < far.
NEAR_BELOW_M = 1.0
FAR_ABOVE_M = 3.0
# Depth edges: a true edge is a label change with a depth jump above 10 %; a predicted edge a
# local maximum of the log-depth central-difference magnitude above half of that.
EDGE_JUMP_LOG = math.log(1.1)
EDGE_MIN_TRUE_PIXELS = 50
EDGE_CAP_PX = 10.0
EDGE_RECALL_PX = 2.0
PICTURE_ERROR_MAX = 0.5


def scale_prediction(gt: np.ndarray, pred: np.ndarray,
                     max_depth_m: float) -> tuple[np.ndarray, float] | None:
    """The median-scaled, clamped prediction in float64, NaN where the pixel is not evaluated
    (evaluated: 0 < gt <= max_depth and a finite prediction), and the ratio. None when no pixel
    is evaluated or the prediction's median is not positive (as `fisheye-depth eval`)."""
    with np.errstate(invalid="ignore"):
        mask = np.isfinite(pred) & (gt > 0) & (gt <= max_depth_m)
    if not mask.any():
        return None
    g = gt[mask].astype(np.float64)
    p = pred[mask].astype(np.float64)
    pred_median = float(np.median(p))
    ratio = float(np.median(g)) / pred_median if pred_median != 0 else math.inf
    if not (pred_median > 0 and math.isfinite(ratio)):
        return None
    scaled = np.full(gt.shape, np.nan)
    scaled[mask] = np.clip(p * ratio, MIN_DEPTH_M, max_depth_m)
    return scaled, ratio


def errors(gt: np.ndarray, scaled: np.ndarray) -> dict[str, float]:
    """Monodepth2's compute_errors over the pixels where `scaled` is finite."""
    mask = np.isfinite(scaled)
    g = gt[mask].astype(np.float64)
    p = scaled[mask]
    thresh = np.maximum(g / p, p / g)
    return {
        "abs_rel": float(np.mean(np.abs(g - p) / g)),
        "sq_rel": float(np.mean((g - p) ** 2 / g)),
        "rmse": float(np.sqrt(np.mean((g - p) ** 2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(g) - np.log(p)) ** 2))),
        "a1": float(np.mean(thresh < 1.25)),
        "a2": float(np.mean(thresh < 1.25**2)),
        "a3": float(np.mean(thresh < 1.25**3)),
    }


def depth_metrics(gt: np.ndarray, pred: np.ndarray, max_depth_m: float) -> dict[str, float] | None:
    scaled = scale_prediction(gt, pred, max_depth_m)
    return None if scaled is None else errors(gt, scaled[0])


def class_masks(labels: np.ndarray) -> dict[str, np.ndarray]:
    """Pixels of each surface class: room (faces 1-6 and structural boxes), furniture, body."""
    return {
        "room": ((labels >= 1) & (labels <= 6))
        | ((labels >= STRUCTURE_FIRST_LABEL) & (labels < BODY_FIRST_LABEL)),
        "furniture": (labels >= 7) & (labels < STRUCTURE_FIRST_LABEL),
        "body": labels >= BODY_FIRST_LABEL,
    }


def band_masks(gt: np.ndarray) -> dict[str, np.ndarray]:
    """Pixels of each ground-truth depth band: near < 1 m <= mid <= 3 m < far."""
    with np.errstate(invalid="ignore"):
        return {
            "near": gt < NEAR_BELOW_M,
            "mid": (gt >= NEAR_BELOW_M) & (gt <= FAR_ABOVE_M),
            "far": gt > FAR_ABOVE_M,
        }


def region_abs_rel(gt: np.ndarray, scaled: np.ndarray, masks: dict[str, np.ndarray],
                   min_pixels: int = MIN_REGION_PIXELS) -> dict[str, float]:
    """abs_rel of each region with at least `min_pixels` evaluated pixels."""
    evaluated = np.isfinite(scaled)
    out = {}
    for name, mask in masks.items():
        m = mask & evaluated
        if m.sum() >= max(min_pixels, 1):
            g = gt[m].astype(np.float64)
            out[name] = float(np.mean(np.abs(g - scaled[m]) / g))
    return out


def true_edges(gt: np.ndarray, labels: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Both pixels of every 4-neighbour pair that are valid, differ in label and whose true
    depths differ by more than 10 % (|ln(gt_p / gt_q)| > ln 1.1)."""
    log_gt = np.log(np.where(valid, gt, 1.0).astype(np.float64))
    edges = np.zeros(gt.shape, bool)
    for axis in (0, 1):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        a, b = tuple(a), tuple(b)
        jump = (valid[a] & valid[b] & (labels[a] != labels[b])
                & (np.abs(log_gt[a] - log_gt[b]) > EDGE_JUMP_LOG))
        edges[a] |= jump
        edges[b] |= jump
    return edges


def predicted_edges(scaled: np.ndarray) -> np.ndarray:
    """Valid pixels whose log-depth central-difference magnitude m = |(gx, gy)| exceeds
    ln(1.1) / 2 and is >= both neighbours' m along x when |gx| >= |gy|, else along y.
    gx = ln p(x+1) - ln p(x-1) where both are valid, else 0 (also on the image border); gy
    likewise; m = 0 outside the valid pixels."""
    valid = np.isfinite(scaled)
    log_p = np.log(np.where(valid, scaled, 1.0))
    h, w = scaled.shape
    gx = np.zeros((h, w))
    gy = np.zeros((h, w))
    gx[:, 1:-1] = np.where(valid[:, 2:] & valid[:, :-2], log_p[:, 2:] - log_p[:, :-2], 0.0)
    gy[1:-1, :] = np.where(valid[2:, :] & valid[:-2, :], log_p[2:, :] - log_p[:-2, :], 0.0)
    m = np.where(valid, np.hypot(gx, gy), 0.0)
    padded = np.pad(m, 1)
    left, right = padded[1:-1, :-2], padded[1:-1, 2:]
    up, down = padded[:-2, 1:-1], padded[2:, 1:-1]
    along_x = np.abs(gx) >= np.abs(gy)
    maximum = np.where(along_x, (m >= left) & (m >= right), (m >= up) & (m >= down))
    return valid & (m > EDGE_JUMP_LOG / 2) & maximum


def distance_to(mask: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance of every pixel to the nearest pixel of `mask` (inf when empty)."""
    if not mask.any():
        return np.full(mask.shape, np.inf)
    src = np.where(mask, 0, 255).astype(np.uint8)
    return cv2.distanceTransform(src, cv2.DIST_L2, cv2.DIST_MASK_PRECISE).astype(np.float64)


def edge_scores(gt: np.ndarray, scaled: np.ndarray, labels: np.ndarray,
                min_true_pixels: int = EDGE_MIN_TRUE_PIXELS) -> dict[str, float] | None:
    """completeness_px, accuracy_px (NaN without a predicted edge near a true one) and recall of
    one image; None with fewer than `min_true_pixels` true edge pixels."""
    valid = np.isfinite(scaled)
    truth = true_edges(gt, labels, valid)
    if truth.sum() < max(min_true_pixels, 1):
        return None
    pred = predicted_edges(scaled)
    to_pred = distance_to(pred)[truth]
    to_truth = distance_to(truth)[pred]
    near = to_truth[to_truth <= EDGE_CAP_PX]
    return {
        "completeness_px": float(np.mean(np.minimum(to_pred, EDGE_CAP_PX))),
        "accuracy_px": float(np.mean(near)) if near.size else float("nan"),
        "recall": float(np.mean(to_pred <= EDGE_RECALL_PX)),
    }


def content_metrics(gt: np.ndarray, scaled: np.ndarray, labels: np.ndarray | None,
                    min_region_pixels: int = MIN_REGION_PIXELS,
                    min_edge_pixels: int = EDGE_MIN_TRUE_PIXELS) -> dict:
    """The per-image content scores: classes and edges need labels, bands do not."""
    out = {"bands": region_abs_rel(gt, scaled, band_masks(gt), min_region_pixels),
           "classes": {}, "edges": None}
    if labels is not None:
        out["classes"] = region_abs_rel(gt, scaled, class_masks(labels), min_region_pixels)
        out["edges"] = edge_scores(gt, scaled, labels, min_edge_pixels)
    return out


def _colour(values: np.ndarray, lo: float, hi: float, valid: np.ndarray) -> np.ndarray:
    t = np.clip((np.where(valid, values, lo) - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
    bgr = cv2.applyColorMap(np.round(t * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    bgr[~valid] = 0
    return bgr


def picture(image: np.ndarray | None, gt: np.ndarray, scaled: np.ndarray) -> np.ndarray:
    """frame | true inverse depth | predicted inverse depth | abs_rel error (BGR, 4W x H): the
    two depths on one turbo scale (the 2nd..98th percentile of the true inverse depth), the
    error on 0..0.5; pixels that are not evaluated are black."""
    h, w = gt.shape
    valid = np.isfinite(scaled)
    frame = np.zeros((h, w, 3), np.uint8)
    if image is not None and image.shape[:2] == (h, w):
        frame = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image
    inv_gt = np.where(valid, 1.0 / np.where(valid, gt, 1.0), np.nan)
    inv_pred = np.where(valid, 1.0 / np.where(valid, scaled, 1.0), np.nan)
    lo, hi = (np.percentile(inv_gt[valid], [2, 98]) if valid.any() else (0.0, 1.0))
    error = np.where(valid, np.abs(gt - np.where(valid, scaled, 0.0)) / np.where(valid, gt, 1.0), 0)
    return np.concatenate([frame, _colour(inv_gt, lo, hi, valid), _colour(inv_pred, lo, hi, valid),
                           _colour(error, 0.0, PICTURE_ERROR_MAX, valid)], axis=1)


def _plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    centroid = points.mean(0)
    _, _, vt = np.linalg.svd(points - centroid, full_matrices=False)
    normal = vt[-1]
    rms = float(np.sqrt(np.mean(((points - centroid) @ normal) ** 2)))
    return normal, rms


def geometry_metrics(depth: np.ndarray, gt: np.ndarray, labels: np.ndarray,
                     rays: np.ndarray) -> dict[str, list[float]]:
    """Per-face flatness errors and per-wall angle errors of one image."""
    flatness, angles = [], []
    normals_pred, normals_gt = {}, {}
    for label in np.unique(labels):
        if label == 0 or label >= BODY_FIRST_LABEL:
            continue
        mask = (labels == label) & np.isfinite(depth) & np.isfinite(gt) & (depth > 0)
        if mask.sum() < MIN_FACE_PIXELS:
            continue
        points = depth[mask, None] * rays[mask]
        normal, rms = _plane(points)
        flatness.append(rms / float(np.mean(depth[mask])))
        normals_pred[int(label)] = normal
        normals_gt[int(label)], _ = _plane(gt[mask, None] * rays[mask])
    if FLOOR_LABEL in normals_pred:
        for wall in WALL_LABELS:
            if wall not in normals_pred:
                continue
            def angle(normals):
                c = abs(float(normals[wall] @ normals[FLOOR_LABEL]))
                return float(np.degrees(np.arccos(np.clip(c, 0.0, 1.0))))
            angles.append(abs(angle(normals_pred) - angle(normals_gt)))
    return {"flatness": flatness, "wall_floor_angle_deg": angles}


def _condition(root: pathlib.Path) -> str:
    toml = root / "dataset.toml"
    if toml.is_file():
        match = re.search(r'^condition\s*=\s*"([^"]+)"', toml.read_text(), re.MULTILINE)
        if match:
            return match.group(1)
    return "unknown"


def _frames(root: pathlib.Path, every: int) -> list[tuple[int, str]]:
    entries = []
    for line in (root / "mav0/cam0/data.csv").read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        ts, name = (f.strip() for f in line.split(",")[:2])
        entries.append((int(ts), name))
    return entries[::every]


class OnnxStudent:
    def __init__(self, path: pathlib.Path, threads: int = 1) -> None:
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        shape = self.session.get_inputs()[0].shape
        self.channels, self.height, self.width = int(shape[1]), int(shape[2]), int(shape[3])

    def sigmoid(self, image_u8: np.ndarray) -> np.ndarray:
        """The network output at network size for an 8-bit sensor frame."""
        x = cv2.resize(image_u8.astype(np.float32) / 255.0, (self.width, self.height),
                       interpolation=cv2.INTER_LINEAR)
        x = np.broadcast_to(x[None, None], (1, self.channels, self.height, self.width))
        name = self.session.get_inputs()[0].name
        return self.session.run(None, {name: np.ascontiguousarray(x, dtype=np.float32)})[0][0, 0]

    def depth(self, image_u8: np.ndarray) -> np.ndarray:
        h, w = image_u8.shape
        s = cv2.resize(self.sigmoid(image_u8), (w, h), interpolation=cv2.INTER_LINEAR)
        return 1.0 / (DISP_A * s + DISP_B)


def teacher_as_depth(teacher: np.ndarray, gt: np.ndarray, max_depth_m: float) -> np.ndarray:
    """The teacher is inverse depth up to an unknown scale and shift: fit both by least squares
    to the ground truth's inverse depth (MiDaS's evaluation protocol), then invert."""
    mask = np.isfinite(teacher) & np.isfinite(gt) & (gt > 0) & (gt <= max_depth_m)
    a = np.stack([teacher[mask], np.ones(mask.sum())], 1).astype(np.float64)
    (scale, shift), *_ = np.linalg.lstsq(a, 1.0 / gt[mask].astype(np.float64), rcond=None)
    disparity = scale * teacher + shift
    disparity = np.maximum(disparity, 1.0 / max_depth_m)
    return (1.0 / disparity).astype(np.float32)


def teacher_pseudo_depth(teacher: np.ndarray) -> np.ndarray:
    """The teacher without ground truth: the training side's positive pseudo-depth (min-max
    normalised, disparity in [0.05, 1], inverted; losses.teacher_pseudo_depth), then only the
    median scaling of the metrics, like the students."""
    lo, hi = np.nanmin(teacher), np.nanmax(teacher)
    disparity = 0.05 + 0.95 * (teacher - lo) / max(hi - lo, 1e-12)
    return (1.0 / disparity).astype(np.float32)


class _Bucket:
    """The per-image scores of a set of images."""

    def __init__(self) -> None:
        self.depth: list[dict] = []
        self.flatness: list[float] = []
        self.angle: list[float] = []
        self.classes: dict[str, list[float]] = {"room": [], "furniture": [], "body": []}
        self.bands: dict[str, list[float]] = {"near": [], "mid": [], "far": []}
        self.edges: list[dict] = []

    def add(self, metrics: dict, content: dict) -> None:
        self.depth.append(metrics)
        for name, value in content["classes"].items():
            self.classes[name].append(value)
        for name, value in content["bands"].items():
            self.bands[name].append(value)
        if content["edges"] is not None:
            self.edges.append(content["edges"])


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else float("nan")


def _summarise(buckets: list[_Bucket]) -> dict:
    depth = [m for b in buckets for m in b.depth]
    out = {k: float(np.mean([m[k] for m in depth])) for k in depth[0]} if depth else {}
    flat = [f for b in buckets for f in b.flatness]
    ang = [a for b in buckets for a in b.angle]
    out["flatness"] = _mean(flat)
    out["wall_floor_angle_error_deg"] = _mean(ang)
    out["images"] = len(depth)

    def regions(attr: str) -> dict:
        names = getattr(buckets[0], attr) if buckets else {}
        return {n: {"abs_rel": _mean(v := [x for b in buckets for x in getattr(b, attr)[n]]),
                    "images": len(v)} for n in names}

    out["classes"] = regions("classes")
    out["bands"] = regions("bands")
    edges = [e for b in buckets for e in b.edges]
    accuracy = [e["accuracy_px"] for e in edges if math.isfinite(e["accuracy_px"])]
    out["edges"] = {"completeness_px": _mean([e["completeness_px"] for e in edges]),
                    "accuracy_px": _mean(accuracy),
                    "recall": _mean([e["recall"] for e in edges]),
                    "images": len(edges), "accuracy_images": len(accuracy)}
    return out


def evaluate(roots: list[pathlib.Path], predict, every: int, max_depth_m: float,
             pred_out: pathlib.Path | None = None, pictures: pathlib.Path | None = None,
             pictures_every: int = 10) -> dict:
    """Scores `predict(image, cam, stem, gt) -> depth` on every `every`th frame of each root;
    `pictures` receives every `pictures_every`th evaluated image of a sequence as a PNG."""
    per_condition: dict[str, _Bucket] = {}
    per_sequence: dict[str, list[float]] = {}
    skipped = 0
    # Sequences are named by their folder; two sets with the same folder names (a standard and
    # a varied held-out set, both s101-normal ...) are told apart by the set's folder.
    names = [root.name for root in roots]
    for root in roots:
        key = (root.name if names.count(root.name) == 1
               else f"{root.parent.parent.name}/{root.name}")
        cam = root / "mav0/cam0"
        camera, _ = read_sensor_yaml(cam / "sensor.yaml")
        rays, _ = camera.z_plane_rays()
        condition = _condition(root)
        bucket = per_condition.setdefault(condition, _Bucket())
        sequence = per_sequence.setdefault(key, [])
        evaluated = 0
        for ts, name in _frames(root, every):
            stem = pathlib.Path(name).stem
            image = cv2.imread(str(cam / "data" / name), cv2.IMREAD_GRAYSCALE)
            gt = np.load(cam / "depth" / f"{stem}.npy")
            labels_path = cam / "labels" / f"{stem}.png"
            labels = (cv2.imread(str(labels_path), cv2.IMREAD_UNCHANGED)
                      if labels_path.is_file() else None)
            depth = predict(image, cam, stem, gt)
            depth = np.where(np.isfinite(gt), depth, np.nan).astype(np.float32)
            if pred_out is not None:
                out_dir = pred_out / root.name / "depth"
                out_dir.mkdir(parents=True, exist_ok=True)
                np.save(out_dir / f"{stem}.npy", depth)
            scaled = scale_prediction(gt, depth, max_depth_m)
            if scaled is None:
                skipped += 1
                continue
            metrics = errors(gt, scaled[0])
            content = content_metrics(gt, scaled[0], labels)
            bucket.add(metrics, content)
            sequence.append(metrics["abs_rel"])
            if labels is not None:
                geo = geometry_metrics(depth, gt, labels, rays)
                bucket.flatness.extend(geo["flatness"])
                bucket.angle.extend(geo["wall_floor_angle_deg"])
            if pictures is not None and evaluated % pictures_every == 0:
                out_dir = pictures / root.name
                out_dir.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(out_dir / f"{stem}.png"), picture(image, gt, scaled[0]))
            evaluated += 1

    result = _summarise(list(per_condition.values()))
    result["conditions"] = {c: _summarise([b]) for c, b in sorted(per_condition.items())}
    result["sequences"] = {n: {"abs_rel": _mean(v), "images": len(v)}
                           for n, v in sorted(per_sequence.items())}
    result["skipped_images"] = skipped
    result["max_depth_m"] = max_depth_m
    return result


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", action="append", required=True)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--model", type=pathlib.Path, help="ONNX student")
    src.add_argument("--teacher", choices=["lstsq", "pseudo-depth"],
                     help="score the teacher maps: scale and shift fitted to the ground truth "
                     "in inverse depth (MiDaS's protocol), or the training pseudo-depth")
    src.add_argument("--constant", action="store_true",
                     help="score a constant depth (the floor any depth map must beat)")
    src.add_argument("--prior", type=pathlib.Path,
                     help="score a per-pixel prior of fisheye_distill.prior (.npy [H, W]): the "
                     "lens's average room, blind to the scene")
    p.add_argument("--every", type=int, default=6, help="every Nth frame")
    p.add_argument("--max-depth", type=float, default=20.0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--pred-out", type=pathlib.Path, help="also write predictions here")
    p.add_argument("--json", type=pathlib.Path)
    p.add_argument("--pictures", type=pathlib.Path,
                   help="write DIR/<sequence>/<timestamp>.png: frame | true | predicted inverse "
                   "depth | abs_rel error")
    p.add_argument("--pictures-every", type=int, default=10,
                   help="a picture of every Nth evaluated frame of a sequence")
    a = p.parse_args(argv)
    roots = sorted({pathlib.Path(x) for pattern in a.data
                    for x in glob.glob(os.path.expanduser(pattern))})
    if not roots:
        p.error(f"--data {a.data}: no dataset folder matches")
    if a.constant:
        def predict(image, cam, stem, gt):
            return np.ones_like(gt)
    elif a.teacher:
        def predict(image, cam, stem, gt):
            teacher = np.load(cam / "teacher" / f"{stem}.npy")
            if a.teacher == "lstsq":
                return teacher_as_depth(teacher, gt, a.max_depth)
            return teacher_pseudo_depth(teacher)
    elif a.prior:
        prior = np.load(a.prior).astype(np.float32)

        def predict(image, cam, stem, gt):
            if prior.shape != gt.shape:
                raise SystemExit(f"{a.prior}: shape {prior.shape}, the frames are {gt.shape}")
            return prior
    else:
        student = OnnxStudent(a.model, a.threads)

        def predict(image, cam, stem, gt):
            return student.depth(image)
    result = evaluate(roots, predict, a.every, a.max_depth, a.pred_out, a.pictures,
                      max(a.pictures_every, 1))
    text = json.dumps(result, indent=1)
    if a.json:
        a.json.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
