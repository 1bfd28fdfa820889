#!/usr/bin/env python3
"""Regenerates tests/golden/lens_opencv.json: where the pixels of one lens meet another lens's
image along the same ray, by OpenCV's cv::fisheye, the reference the lens-resampling tables in
crates/fisheye-depth/src/infer/lens.rs are checked against (tests/integration/lens.rs).

Run from the repository root with a Python that has numpy and opencv-python-headless:

    python tests/golden/make_lens_golden.py

For each pair (destination camera -> source camera, both from the configs, at the sizes the
service uses them) it writes rows [u_dst, v_dst, u_src, v_src]: every 16th destination pixel
(integer pixel centres, OpenCV's convention) whose incidence angle is below 89.5 degrees (where
OpenCV's x = X/Z is defined), unprojected by cv2.fisheye.undistortPoints (iterated to
convergence), and the same ray projected into the source by cv2.fisheye.projectPoints. Rows
whose source pixel falls outside the source image are kept: the service must leave those pixels
out. Numbers are written with full float precision.
"""

import json
import math
import platform
import tomllib
from pathlib import Path

import cv2
import numpy as np

OUTPUT = "tests/golden/lens_opencv.json"
STEP_PX = 16
MAX_INCIDENCE_RAD = math.radians(89.5)
UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)
# (destination, source): the running camera's pixels sample the student's training camera at
# the network's size (the depth, back), and the network's pixels sample the running camera
# (the frame, forward).
PAIRS = [
    (("configs/tum-vi-512.toml", None), ("configs/synthetic.toml", (320, 192))),
    (("configs/synthetic.toml", (320, 192)), ("configs/tum-vi-512.toml", None)),
    (("configs/fisheye-150-640x480.toml", None), ("configs/synthetic.toml", (320, 192))),
]


def camera(config, size):
    cam = tomllib.loads(Path(config).read_text())["camera"][0]
    c = {"fx": cam["fx-px"], "fy": cam["fy-px"], "cx": cam["cx-px"], "cy": cam["cy-px"],
         "k": cam["distortion"], "width": cam["width"], "height": cam["height"]}
    if size is not None:
        # Resized as the service resizes (half-pixel centres: u' = (u + 0.5) s - 0.5).
        sx, sy = size[0] / c["width"], size[1] / c["height"]
        c = {"fx": c["fx"] * sx, "fy": c["fy"] * sy, "cx": (c["cx"] + 0.5) * sx - 0.5,
             "cy": (c["cy"] + 0.5) * sy - 0.5, "k": c["k"], "width": size[0], "height": size[1]}
    return c


def matrices(c):
    K = np.array([[c["fx"], 0.0, c["cx"]], [0.0, c["fy"], c["cy"]], [0.0, 0.0, 1.0]])
    return K, np.array(c["k"], dtype=np.float64)


def rows(dst, src):
    us, vs = np.meshgrid(np.arange(0, dst["width"], STEP_PX, dtype=np.float64),
                         np.arange(0, dst["height"], STEP_PX, dtype=np.float64))
    pixels = np.stack([us.ravel(), vs.ravel()], axis=1)
    theta_d = np.hypot((pixels[:, 0] - dst["cx"]) / dst["fx"], (pixels[:, 1] - dst["cy"]) / dst["fy"])
    k = dst["k"]
    thetas = np.linspace(0, MAX_INCIDENCE_RAD, 100001)
    t2 = thetas**2
    limit = (thetas * (1 + k[0] * t2 + k[1] * t2**2 + k[2] * t2**3 + k[3] * t2**4)).max()
    pixels = pixels[theta_d < limit * 0.999]
    K, D = matrices(dst)
    normalized = cv2.fisheye.undistortPoints(pixels.reshape(-1, 1, 2), K, D,
                                             criteria=UNDISTORT_CRITERIA).reshape(-1, 2)
    points = np.concatenate([normalized, np.ones((len(normalized), 1))], axis=1)
    K, D = matrices(src)
    projected, _ = cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                             K, D)
    projected = projected.reshape(-1, 2)
    return [[float(a), float(b), float(c), float(d)]
            for (a, b), (c, d) in zip(pixels, projected)]


def main():
    pairs = []
    for (dst_config, dst_size), (src_config, src_size) in PAIRS:
        dst, src = camera(dst_config, dst_size), camera(src_config, src_size)
        pairs.append({"destination": {"config": dst_config, **dst},
                      "source": {"config": src_config, **src},
                      "rows": rows(dst, src)})
    golden = {"header": {"generator": "tests/golden/make_lens_golden.py",
                         "opencv_version": cv2.__version__, "numpy_version": np.__version__,
                         "python_version": platform.python_version(),
                         "columns": ["u_dst_px", "v_dst_px", "u_src_px", "v_src_px"]},
              "pairs": pairs}
    Path(OUTPUT).write_text(json.dumps(golden, separators=(",", ":")) + "\n")
    print(f"wrote {OUTPUT}: " + ", ".join(str(len(p["rows"])) for p in pairs) + " rows")


if __name__ == "__main__":
    main()
