#!/usr/bin/env python3
"""Regenerates tests/golden/camera_opencv.json: OpenCV's cv::fisheye results for every camera of
the example configs, the reference the Kannala-Brandt model in crates/fisheye-depth/src/camera is checked against.

Run from the repository root with a Python that has numpy and opencv-python-headless:

    python tests/golden/make_camera_golden.py

Last generated with OpenCV 5.1.0 (opencv-python-headless), numpy 2.4.6, Python 3.11.7. The exact
versions used are written into the JSON header.

For each camera it writes
  - "project": rows [X, Y, Z, u, v]: points in front of the camera (z > 0) whose incidence angle
    is within what the image covers (and below 90 degrees, where OpenCV's x = X/Z is defined),
    with their pixels from cv2.fisheye.projectPoints (rvec = tvec = 0). Includes points on and
    near the optical axis and points seen near the image corners.
  - "unproject": rows [u, v, x, y]: pixels inside the image (-0.5 .. size - 0.5) whose incidence
    angle is below 90 degrees, with the normalised coordinates x = X/Z, y = Y/Z from
    cv2.fisheye.undistortPoints, iterated to convergence (100 iterations, eps 1e-15). Includes the
    principal point, pixels near it and pixels near the corners.
Numbers are written with full float precision (Python's repr).
"""

import json
import math
import sys
import tomllib
from pathlib import Path

import cv2
import numpy as np

CONFIGS = ["configs/synthetic.toml", "configs/glasses.toml", "configs/tum-vi-512.toml"]
OUTPUT = "tests/golden/camera_opencv.json"
SEED = 20261213
RANDOM_POINT_COUNT = 440
AXIS_POINT_COUNT = 20
CORNER_POINT_COUNT = 40
RANDOM_PIXEL_COUNT = 440
CENTRE_PIXEL_COUNT = 20
CORNER_PIXEL_COUNT = 40
# OpenCV's projection divides by Z, so only directions strictly in front of the camera qualify.
MAX_INCIDENCE_RAD = math.radians(89.5)
# undistortPoints iterates until a Newton step is below eps; ask it to converge fully.
UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)


def distort(k, theta):
    t2 = theta * theta
    return theta * (1 + k[0] * t2 + k[1] * t2**2 + k[2] * t2**3 + k[3] * t2**4)


def undistort_theta(k, theta_d, theta_hi=math.pi / 2):
    """Bisection on [0, theta_hi]; only used to choose samples, never written as a result."""
    lo, hi = 0.0, theta_hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if distort(k, mid) < theta_d:
            lo = mid
        else:
            hi = mid
    return lo


def check_monotonic(k, theta_hi):
    thetas = np.linspace(0, theta_hi, 10001)
    values = distort(k, thetas)
    if not np.all(np.diff(values) > 0):
        sys.exit(f"distortion {k} is not increasing up to {math.degrees(theta_hi):.1f} deg")


def normalized_radius(cam, u, v):
    return math.hypot((u - cam["cx"]) / cam["fx"], (v - cam["cy"]) / cam["fy"])


def image_corners(cam):
    right, bottom = cam["width"] - 0.5, cam["height"] - 0.5
    return [(-0.5, -0.5), (right, -0.5), (-0.5, bottom), (right, bottom)]


def cv_matrices(cam):
    K = np.array([[cam["fx"], 0.0, cam["cx"]], [0.0, cam["fy"], cam["cy"]], [0.0, 0.0, 1.0]])
    D = np.array(cam["k"], dtype=np.float64)
    return K, D


def cv_project(cam, points):
    K, D = cv_matrices(cam)
    pixels, _ = cv2.fisheye.projectPoints(
        points.reshape(-1, 1, 3).astype(np.float64), np.zeros(3), np.zeros(3), K, D
    )
    return pixels.reshape(-1, 2)


def cv_undistort(cam, pixels):
    K, D = cv_matrices(cam)
    normalized = cv2.fisheye.undistortPoints(
        pixels.reshape(-1, 1, 2).astype(np.float64), K, D, criteria=UNDISTORT_CRITERIA
    )
    return normalized.reshape(-1, 2)


def direction(theta, phi):
    return np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])


def sample_points(cam, rng):
    k = cam["k"]
    check_monotonic(k, math.pi / 2)
    corner_radius = max(normalized_radius(cam, u, v) for u, v in image_corners(cam))
    theta_cover = min(undistort_theta(k, corner_radius), MAX_INCIDENCE_RAD)
    points = []
    # Uniform in solid angle within the covered cone, at random depths.
    cos_lo = math.cos(theta_cover)
    for _ in range(RANDOM_POINT_COUNT):
        theta = math.acos(rng.uniform(cos_lo, 1.0))
        depth_m = rng.uniform(0.05, 30.0)
        points.append(direction(theta, rng.uniform(0, 2 * math.pi)) * depth_m)
    # On and near the optical axis, down to radii where OpenCV switches to its r < 1e-8 branch.
    points.append(np.array([0.0, 0.0, 1.0]))
    points.append(np.array([0.0, 0.0, 7.5]))
    for i in range(AXIS_POINT_COUNT - 2):
        theta = 10.0 ** rng.uniform(-12, -2)
        points.append(direction(theta, rng.uniform(0, 2 * math.pi)) * rng.uniform(0.1, 10.0))
    # Near the corners: a few pixels inside each corner, lifted to a ray with the same polynomial.
    per_corner = CORNER_POINT_COUNT // 4
    for u, v in image_corners(cam):
        for _ in range(per_corner):
            du, dv = rng.uniform(0, 4), rng.uniform(0, 4)
            pu = u + du if u < cam["cx"] else u - du
            pv = v + dv if v < cam["cy"] else v - dv
            xd, yd = (pu - cam["cx"]) / cam["fx"], (pv - cam["cy"]) / cam["fy"]
            theta_d = math.hypot(xd, yd)
            theta = min(undistort_theta(k, theta_d), MAX_INCIDENCE_RAD)
            points.append(direction(theta, math.atan2(yd, xd)) * rng.uniform(0.2, 10.0))
    points = np.array(points)
    assert np.all(points[:, 2] > 0)
    return points


def sample_pixels(cam, rng):
    k = cam["k"]
    # OpenCV clamps theta_d to pi/2 before undistorting; below 90 degrees that never triggers.
    theta_d_limit = min(distort(k, MAX_INCIDENCE_RAD), math.pi / 2)
    w, h = cam["width"], cam["height"]
    pixels = []

    def keep(u, v):
        if -0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5 and normalized_radius(cam, u, v) < theta_d_limit:
            pixels.append((u, v))
            return True
        return False

    while len(pixels) < RANDOM_PIXEL_COUNT:
        keep(rng.uniform(-0.5, w - 0.5), rng.uniform(-0.5, h - 0.5))
    keep(cam["cx"], cam["cy"])
    for _ in range(CENTRE_PIXEL_COUNT - 1):
        offset = 10.0 ** rng.uniform(-9, 0)
        angle = rng.uniform(0, 2 * math.pi)
        keep(cam["cx"] + offset * math.cos(angle), cam["cy"] + offset * math.sin(angle))
    per_corner = CORNER_PIXEL_COUNT // 4
    for u, v in image_corners(cam):
        kept = 0
        for _ in range(1000):
            du, dv = rng.uniform(0, 6), rng.uniform(0, 6)
            pu = u + du if u < cam["cx"] else u - du
            pv = v + dv if v < cam["cy"] else v - dv
            kept += keep(pu, pv)
            if kept == per_corner:
                break
    return np.array(pixels)


def load_cameras(path):
    with open(path, "rb") as f:
        config = tomllib.load(f)
    cameras = []
    for raw in config["camera"]:
        if "calibration-file" in raw:
            sys.exit(f"{path}: camera {raw['name']} names a calibration file; only inline intrinsics are supported")
        cameras.append(
            {
                "config": path,
                "name": raw["name"],
                "width": raw["width"],
                "height": raw["height"],
                "fx": raw["fx-px"],
                "fy": raw["fy-px"],
                "cx": raw["cx-px"],
                "cy": raw["cy-px"],
                "k": list(raw["distortion"]),
            }
        )
    return cameras


def rows(array):
    return [[float(x) for x in row] for row in array]


def main():
    rng = np.random.default_rng(SEED)
    cameras = []
    for path in CONFIGS:
        for cam in load_cameras(path):
            points = sample_points(cam, rng)
            projected = cv_project(cam, points)
            pixels = sample_pixels(cam, rng)
            normalized = cv_undistort(cam, pixels)
            # OpenCV marks points it could not undistort with -1e6.
            converged = np.all(np.abs(normalized) < 1e5, axis=1)
            if not np.all(converged):
                sys.exit(f"{path} {cam['name']}: undistortPoints did not converge for {pixels[~converged]}")
            cam["project"] = rows(np.hstack([points, projected]))
            cam["unproject"] = rows(np.hstack([pixels, normalized]))
            cameras.append(cam)
    golden = {
        "header": {
            "generator": "tests/golden/make_camera_golden.py",
            "opencv_version": cv2.__version__,
            "numpy_version": np.__version__,
            "python_version": sys.version.split()[0],
            "seed": SEED,
            "project_columns": ["X", "Y", "Z", "u_px", "v_px"],
            "unproject_columns": ["u_px", "v_px", "x_over_z", "y_over_z"],
            "undistort_criteria": {"max_count": UNDISTORT_CRITERIA[1], "eps": UNDISTORT_CRITERIA[2]},
        },
        "cameras": cameras,
    }
    text = json.dumps(golden, separators=(",", ":"))
    Path(OUTPUT).write_text(text + "\n")
    print(f"wrote {OUTPUT}: {len(cameras)} cameras, {len(text) / 1e3:.0f} kB")


if __name__ == "__main__":
    main()
