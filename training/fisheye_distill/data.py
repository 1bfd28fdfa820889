"""ASL / EuRoC sequences (as `fisheye-depth synth` writes them, or a user's recording with
teacher maps): frames, the stand-in or real teacher, ground truth where present, the
Kannala-Brandt calibration from sensor.yaml, and 3-frame snippets with static-frame filtering.

Layout (docs/dataset.md): mav0/camN/{data.csv, data/<ts>.png, teacher/<ts>.npy,
depth/<ts>.npy, sensor.yaml}, mav0/state_groundtruth_estimate0/data.csv.
"""

from __future__ import annotations

import dataclasses
import pathlib
import re

import cv2
import numpy as np

from .camera import KannalaBrandt


class DatasetError(Exception):
    pass


def _yaml_list(text: str, key: str, path: pathlib.Path) -> list[float]:
    """A flow list `key: [a, b, ...]` (possibly over several lines) or a Kalibr-style matrix
    `key: {.. data: [..]}` / `key:\n  data: [..]`; sensor.yaml needs nothing more."""
    match = re.search(rf"^{re.escape(key)}\s*:\s*\[([^\]]*)\]", text, re.MULTILINE)
    if match is None:
        match = re.search(
            rf"^{re.escape(key)}\s*:.*?data\s*:\s*\[([^\]]*)\]", text, re.MULTILINE | re.DOTALL
        )
    if match is None:
        raise DatasetError(f"{path}: no field `{key}`")
    return [float(x) for x in match.group(1).replace("\n", " ").split(",") if x.strip()]


def read_sensor_yaml(path: pathlib.Path) -> tuple[KannalaBrandt, np.ndarray]:
    """The camera and T_BS (body_from_camera, 4x4) of an EuRoC sensor.yaml."""
    text = path.read_text()
    model = re.search(r"^distortion_model\s*:\s*(\S+)", text, re.MULTILINE)
    if model is None or model.group(1) not in ("equidistant", "kannala_brandt", "fisheye"):
        found = model.group(1) if model else "nothing"
        raise DatasetError(f"{path}: distortion_model must be equidistant, found {found}")
    fx, fy, cx, cy = _yaml_list(text, "intrinsics", path)
    k = _yaml_list(text, "distortion_coefficients", path)
    if len(k) != 4:
        raise DatasetError(f"{path}: expected 4 distortion coefficients, found {len(k)}")
    width, height = (int(x) for x in _yaml_list(text, "resolution", path))
    body_from_camera = np.array(_yaml_list(text, "T_BS", path), dtype=np.float64).reshape(4, 4)
    camera = KannalaBrandt(fx, fy, cx, cy, (k[0], k[1], k[2], k[3]), width, height)
    return camera, body_from_camera


def _quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def read_groundtruth(path: pathlib.Path) -> dict[int, np.ndarray]:
    """timestamp_ns -> world_from_body 4x4, from state_groundtruth_estimate0/data.csv."""
    poses: dict[int, np.ndarray] = {}
    for line in path.read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")]
        pose = np.eye(4)
        pose[:3, 3] = [float(f) for f in fields[1:4]]
        pose[:3, :3] = _quat_wxyz_to_matrix(np.array([float(f) for f in fields[4:8]]))
        poses[int(fields[0])] = pose
    return poses


@dataclasses.dataclass
class Sequence:
    """One camera of one ASL folder, resampled to the training resolution and held in memory."""

    root: pathlib.Path
    camera: KannalaBrandt  # at the stored (training) resolution
    sensor_camera: KannalaBrandt  # at the recorded resolution
    timestamps_ns: list[int]
    images: np.ndarray  # uint8 [N, H, W]
    teacher: np.ndarray | None  # float32 [N, H, W], NaN where invalid
    depth_m: np.ndarray | None  # float32 [N, H, W] z-depth, NaN where invalid
    camera_from_world: list[np.ndarray] | None  # per frame 4x4, where ground truth exists

    def relative_pose(self, target: int, source: int) -> np.ndarray:
        """source_camera_from_target_camera (4x4) from the ground truth."""
        if self.camera_from_world is None:
            raise DatasetError(f"{self.root}: no ground-truth poses")
        return self.camera_from_world[source] @ np.linalg.inv(self.camera_from_world[target])


def _resize(array: np.ndarray, width: int, height: int) -> np.ndarray:
    if array.shape[1] == width and array.shape[0] == height:
        return array
    # Area averaging for downscaling (no aliasing); the camera follows with half-pixel centres.
    return cv2.resize(array, (width, height), interpolation=cv2.INTER_AREA)


def _resize_frame(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """A camera frame at the network size the way the service resizes it (bilinear, half-pixel
    centres: crates/fisheye-depth/src/infer/resample.rs, OpenCV's INTER_LINEAR), so the student trains on the
    input it will be run on."""
    if image.shape[1] == width and image.shape[0] == height:
        return image
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_LINEAR)


def _resize_with_nan(array: np.ndarray, width: int, height: int) -> np.ndarray:
    """Area-resample a map with NaN holes: the mean of the valid part, NaN where none is."""
    valid = np.isfinite(array).astype(np.float32)
    filled = np.where(valid > 0, array, 0.0).astype(np.float32)
    weight = _resize(valid, width, height)
    total = _resize(filled, width, height)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = total / weight
    out[weight < 0.5] = np.nan
    return out.astype(np.float32)


def load_sequence(
    root: pathlib.Path,
    width_px: int,
    height_px: int,
    camera_name: str = "cam0",
    load_depth: bool = False,
    frame_step: int = 1,
    max_frames: int | None = None,
) -> Sequence:
    root = pathlib.Path(root)
    cam_dir = root / "mav0" / camera_name
    csv_path = cam_dir / "data.csv"
    if not csv_path.is_file():
        raise DatasetError(f"{csv_path}: missing (not an ASL folder?)")
    sensor_camera, body_from_camera = read_sensor_yaml(cam_dir / "sensor.yaml")
    entries = []
    for line in csv_path.read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        ts, name = (f.strip() for f in line.split(",")[:2])
        entries.append((int(ts), name))
    entries = entries[::frame_step]
    if max_frames is not None:
        entries = entries[:max_frames]
    images, teacher, depth = [], [], []
    has_teacher = (cam_dir / "teacher").is_dir()
    for ts, name in entries:
        image = cv2.imread(str(cam_dir / "data" / name), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise DatasetError(f"{cam_dir / 'data' / name}: cannot read the image")
        images.append(_resize_frame(image, width_px, height_px))
        stem = pathlib.Path(name).stem
        if has_teacher:
            teacher.append(_resize_with_nan(np.load(cam_dir / "teacher" / f"{stem}.npy"),
                                            width_px, height_px))
        if load_depth:
            depth.append(np.load(cam_dir / "depth" / f"{stem}.npy"))
    gt_path = root / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    camera_from_world = None
    if gt_path.is_file():
        poses = read_groundtruth(gt_path)
        if all(ts in poses for ts, _ in entries):
            camera_from_world = [np.linalg.inv(poses[ts] @ body_from_camera) for ts, _ in entries]
    return Sequence(
        root=root,
        camera=sensor_camera.resized(width_px, height_px),
        sensor_camera=sensor_camera,
        timestamps_ns=[ts for ts, _ in entries],
        images=np.stack(images),
        teacher=np.stack(teacher) if has_teacher else None,
        depth_m=np.stack(depth) if load_depth else None,
        camera_from_world=camera_from_world,
    )


def snippets(
    sequence: Sequence, offset: int, static_threshold: float
) -> list[tuple[int, int, int]]:
    """(t - offset, t, t + offset) index triples whose target moves against both neighbours.

    Static-frame filtering in Monodepth2's sense (its KITTI split drops frames where the camera
    does not move, since the photometric loss learns nothing there and auto-masking would mask
    everything): a snippet is kept when the mean absolute intensity change, in [0, 1], between
    the target and each neighbour is at least `static_threshold`. Image-based, so it works on
    recordings without poses.
    """
    kept = []
    images = sequence.images.astype(np.float32) / 255.0
    for t in range(offset, len(images) - offset):
        before = float(np.mean(np.abs(images[t] - images[t - offset])))
        after = float(np.mean(np.abs(images[t] - images[t + offset])))
        if min(before, after) >= static_threshold:
            kept.append((t - offset, t, t + offset))
    return kept
