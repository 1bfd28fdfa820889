"""The Kannala-Brandt (equidistant) fisheye model: projection in torch (differentiable, per
training step), unprojection in NumPy float64 (solved once per camera, exactly, like the
service's `RayTable`).

Pixel convention: pixel (col, row) has its centre at (u, v) = (col, row), as OpenCV, Kalibr and
the service use. Resizing a W x H image to w x h maps u to (u + 0.5) * w / W - 0.5.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import torch

# Directions at or beyond 90 degrees have no z-depth (z <= 0): the service marks them invalid.
MIN_RAY_Z = 1e-6
FOLD_SCAN_STEPS = 1 << 14
THETA_LIMIT_RAD = math.pi


@dataclasses.dataclass(frozen=True)
class KannalaBrandt:
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    k: tuple[float, float, float, float]
    width_px: int
    height_px: int

    def resized(self, width_px: int, height_px: int) -> KannalaBrandt:
        """The same lens seen through an image resampled to `width_px` x `height_px` (half-pixel
        centres, as the service's preprocessor and cv2.resize)."""
        sx = width_px / self.width_px
        sy = height_px / self.height_px
        return KannalaBrandt(
            fx_px=self.fx_px * sx,
            fy_px=self.fy_px * sy,
            cx_px=(self.cx_px + 0.5) * sx - 0.5,
            cy_px=(self.cy_px + 0.5) * sy - 0.5,
            k=self.k,
            width_px=width_px,
            height_px=height_px,
        )

    def training_camera_json(self) -> str:
        """The `training_camera` metadata of a student trained on this camera's frames (read by
        the service's crates/fisheye-depth/src/infer/lens.rs, which resamples other lenses into
        it)."""
        return json.dumps({"model": "kannala-brandt", "fx": self.fx_px, "fy": self.fy_px,
                           "cx": self.cx_px, "cy": self.cy_px, "k": list(self.k),
                           "width": self.width_px, "height": self.height_px})

    # --- the polynomial -------------------------------------------------------------------

    def distort(self, theta: np.ndarray) -> np.ndarray:
        """theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8) (Eq. 1)."""
        t2 = theta * theta
        k1, k2, k3, k4 = self.k
        return theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))

    def _distort_derivative(self, theta: np.ndarray) -> np.ndarray:
        t2 = theta * theta
        k1, k2, k3, k4 = self.k
        return 1.0 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))

    def theta_max(self) -> float:
        """Where theta_d(theta) stops increasing (the fold), or pi: beyond it no inverse exists."""
        grid = np.linspace(0.0, THETA_LIMIT_RAD, FOLD_SCAN_STEPS + 1)
        derivative = self._distort_derivative(grid)
        folds = np.nonzero(derivative <= 0.0)[0]
        if len(folds) == 0:
            return THETA_LIMIT_RAD
        # Refine the sign change by bisection.
        lo, hi = grid[max(folds[0] - 1, 0)], grid[folds[0]]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if self._distort_derivative(np.array(mid)) > 0.0:
                lo = mid
            else:
                hi = mid
        return float(lo)

    def undistort_theta(self, theta_d: np.ndarray) -> np.ndarray:
        """theta with distort(theta) = theta_d, NaN beyond the fold. Newton's method inside a
        bracket that always holds the root, bisecting when a step would leave it; float64, to
        round-off (this runs once per camera, so exactness costs nothing per frame)."""
        theta_d = np.asarray(theta_d, dtype=np.float64)
        theta_max = self.theta_max()
        theta_d_max = float(self.distort(np.array(theta_max)))
        lo = np.zeros_like(theta_d)
        hi = np.full_like(theta_d, theta_max)
        theta = np.minimum(theta_d, theta_max)
        for _ in range(100):
            residual = self.distort(theta) - theta_d
            lo = np.where(residual < 0.0, theta, lo)
            hi = np.where(residual > 0.0, theta, hi)
            step = residual / np.maximum(self._distort_derivative(theta), 1e-12)
            candidate = theta - step
            outside = (candidate <= lo) | (candidate >= hi) | ~np.isfinite(candidate)
            theta_next = np.where(outside, 0.5 * (lo + hi), candidate)
            if np.all(np.abs(theta_next - theta) <= 1e-15 * (1.0 + theta)):
                theta = theta_next
                break
            theta = theta_next
        return np.where((theta_d >= 0.0) & (theta_d <= theta_d_max), theta, np.nan)

    # --- unprojection (offline) -----------------------------------------------------------

    def z_plane_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Per pixel the ray scaled to z = 1, (x/z, y/z, 1), float32 [H, W, 3], and its validity
        [H, W] bool (inside the image, before the fold, z > 0). A point at z-depth D is D * ray."""
        v, u = np.mgrid[0 : self.height_px, 0 : self.width_px].astype(np.float64)
        return self.rays_at(u, v)

    def rays_at(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mx = (u - self.cx_px) / self.fx_px
        my = (v - self.cy_px) / self.fy_px
        theta_d = np.hypot(mx, my)
        theta = self.undistort_theta(theta_d)
        valid = np.isfinite(theta) & (np.cos(np.nan_to_num(theta)) > MIN_RAY_Z)
        # x/z = (mx / theta_d) tan(theta); at the centre tan(theta)/theta_d -> 1.
        safe_theta = np.where(valid, theta, 0.0)
        scale = np.where(theta_d > 1e-12, np.tan(safe_theta) / np.maximum(theta_d, 1e-300), 1.0)
        rays = np.stack([mx * scale, my * scale, np.ones_like(mx)], axis=-1)
        rays[~valid] = np.nan
        return rays.astype(np.float32), valid

    # --- projection (torch, differentiable) -----------------------------------------------

    def project(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Points [..., 3] in the camera frame to pixels [..., 2] through Eq. 1, and a validity
        mask [...] (in front of the camera, before the fold, inside the image)."""
        x, y, z = points.unbind(-1)
        r = torch.sqrt(x * x + y * y + 1e-20)
        theta = torch.atan2(r, z)
        t2 = theta * theta
        k1, k2, k3, k4 = self.k
        theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        # theta_d / r, with its limit 1/z on the axis.
        factor = theta_d / r
        u = self.fx_px * x * factor + self.cx_px
        v = self.fy_px * y * factor + self.cy_px
        valid = (
            (z > MIN_RAY_Z)
            & (theta < self.theta_max())
            & (u >= -0.5)
            & (u <= self.width_px - 0.5)
            & (v >= -0.5)
            & (v <= self.height_px - 0.5)
        )
        return torch.stack([u, v], dim=-1), valid

    def pixels_to_grid(self, pixels: torch.Tensor) -> torch.Tensor:
        """Pixels [..., 2] to grid_sample coordinates in [-1, 1] (align_corners=False)."""
        gx = (pixels[..., 0] + 0.5) / self.width_px * 2.0 - 1.0
        gy = (pixels[..., 1] + 0.5) / self.height_px * 2.0 - 1.0
        return torch.stack([gx, gy], dim=-1)
