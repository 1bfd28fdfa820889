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


def depth_metrics(gt: np.ndarray, pred: np.ndarray, max_depth_m: float) -> dict[str, float] | None:
    mask = np.isfinite(gt) & (gt > 0) & (gt <= max_depth_m) & np.isfinite(pred) & (pred > 0)
    if not mask.any():
        return None
    g = gt[mask].astype(np.float64)
    p = pred[mask].astype(np.float64)
    p = np.clip(p * (np.median(g) / np.median(p)), 1e-3, max_depth_m)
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
        if label == 0:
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


def evaluate(roots: list[pathlib.Path], predict, every: int, max_depth_m: float,
             pred_out: pathlib.Path | None = None) -> dict:
    per_condition: dict[str, dict[str, list]] = {}
    for root in roots:
        cam = root / "mav0/cam0"
        camera, _ = read_sensor_yaml(cam / "sensor.yaml")
        rays, _ = camera.z_plane_rays()
        condition = _condition(root)
        bucket = per_condition.setdefault(condition, {"depth": [], "flatness": [], "angle": []})
        for ts, name in _frames(root, every):
            stem = pathlib.Path(name).stem
            image = cv2.imread(str(cam / "data" / name), cv2.IMREAD_GRAYSCALE)
            gt = np.load(cam / "depth" / f"{stem}.npy")
            labels = cv2.imread(str(cam / "labels" / f"{stem}.png"), cv2.IMREAD_UNCHANGED)
            depth = predict(image, cam, stem, gt)
            depth = np.where(np.isfinite(gt), depth, np.nan).astype(np.float32)
            if pred_out is not None:
                out_dir = pred_out / root.name / "depth"
                out_dir.mkdir(parents=True, exist_ok=True)
                np.save(out_dir / f"{stem}.npy", depth)
            metrics = depth_metrics(gt, depth, max_depth_m)
            if metrics is not None:
                bucket["depth"].append(metrics)
            geo = geometry_metrics(depth, gt, labels, rays)
            bucket["flatness"].extend(geo["flatness"])
            bucket["angle"].extend(geo["wall_floor_angle_deg"])

    def summarise(buckets: list[dict]) -> dict:
        depth = [m for b in buckets for m in b["depth"]]
        out = {k: float(np.mean([m[k] for m in depth])) for k in depth[0]} if depth else {}
        flat = [f for b in buckets for f in b["flatness"]]
        ang = [a for b in buckets for a in b["angle"]]
        out["flatness"] = float(np.mean(flat)) if flat else float("nan")
        out["wall_floor_angle_error_deg"] = float(np.mean(ang)) if ang else float("nan")
        out["images"] = len(depth)
        return out

    result = summarise(list(per_condition.values()))
    result["conditions"] = {c: summarise([b]) for c, b in sorted(per_condition.items())}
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
    p.add_argument("--every", type=int, default=6, help="every Nth frame")
    p.add_argument("--max-depth", type=float, default=20.0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--pred-out", type=pathlib.Path, help="also write predictions here")
    p.add_argument("--json", type=pathlib.Path)
    a = p.parse_args(argv)
    roots = sorted({pathlib.Path(x) for pattern in a.data for x in glob.glob(pattern)})
    if a.constant:
        def predict(image, cam, stem, gt):
            return np.ones_like(gt)
    elif a.teacher:
        def predict(image, cam, stem, gt):
            teacher = np.load(cam / "teacher" / f"{stem}.npy")
            if a.teacher == "lstsq":
                return teacher_as_depth(teacher, gt, a.max_depth)
            return teacher_pseudo_depth(teacher)
    else:
        student = OnnxStudent(a.model, a.threads)

        def predict(image, cam, stem, gt):
            return student.depth(image)
    result = evaluate(roots, predict, a.every, a.max_depth, a.pred_out)
    text = json.dumps(result, indent=1)
    if a.json:
        a.json.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
