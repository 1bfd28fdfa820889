"""`train` under torchrun: two gloo processes train a few steps on a tiny ASL folder, and the
replicas end with the same weights."""

import json
import os
import pathlib
import subprocess
import sys

import cv2
import numpy as np

from conftest import REPO_ROOT

FIXTURE = REPO_ROOT / "tests/fixtures/training/snippet.npz"
TRAINING = REPO_ROOT / "training"


def write_sequence(root: pathlib.Path, frames: int = 8) -> None:
    """An ASL folder from the fixture's two frames, moving sideways, with teacher maps and
    ground-truth poses (the layout `fisheye-depth synth` writes)."""
    data = np.load(FIXTURE)
    c = data["camera"]
    cam = root / "mav0/cam0"
    (cam / "data").mkdir(parents=True)
    (cam / "teacher").mkdir()
    (cam / "sensor.yaml").write_text(
        "sensor_type: camera\ncamera_model: pinhole\ndistortion_model: equidistant\n"
        f"intrinsics: [{c[0]}, {c[1]}, {c[2]}, {c[3]}]\n"
        f"distortion_coefficients: [{c[4]}, {c[5]}, {c[6]}, {c[7]}]\n"
        f"resolution: [{int(c[8])}, {int(c[9])}]\n"
        "T_BS:\n  cols: 4\n  rows: 4\n  data: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n")
    rows, poses = [], []
    teacher = (2.0 / data["target_depth_m"] - 0.1).astype(np.float32)
    for i in range(frames):
        ts = 1_000_000_000 + i * 33_333_333
        image = data["target"] if i % 2 == 0 else data["source"]
        cv2.imwrite(str(cam / "data" / f"{ts}.png"), np.asarray(image, np.uint8))
        np.save(cam / "teacher" / f"{ts}.npy", teacher)
        rows.append(f"{ts},{ts}.png")
        poses.append(f"{ts},{0.01 * i},0,0,1,0,0,0")
    (cam / "data.csv").write_text("#timestamp [ns],filename\n" + "\n".join(rows) + "\n")
    gt = root / "mav0/state_groundtruth_estimate0"
    gt.mkdir(parents=True)
    (gt / "data.csv").write_text("#timestamp,p_x,p_y,p_z,q_w,q_x,q_y,q_z\n"
                                 + "\n".join(poses) + "\n")


def test_two_processes_keep_identical_replicas(tmp_path):
    write_sequence(tmp_path / "seq")
    out = tmp_path / "run"
    torchrun = pathlib.Path(sys.executable).with_name("torchrun")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(TRAINING)}
    result = subprocess.run(
        [str(torchrun), "--standalone", "--nproc-per-node", "2", "-m", "fisheye_distill.train",
         "--data", str(tmp_path / "seq"), "--out", str(out), "--steps", "3", "--batch", "1",
         "--width", "96", "--height", "64", "--frame-offset", "1", "--static-threshold", "0",
         "--save-every", "2"],
        cwd=TRAINING, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    replicas = json.loads((out / "replicas.json").read_text())
    assert replicas["processes"] == 2
    assert replicas["agree"], replicas
    assert (out / "student.pt").is_file()
    # The two processes drew different batches (their own samplers), yet agree: the gradients
    # were averaged.
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert log[-1]["step"] == 3
