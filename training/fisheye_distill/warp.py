"""Fisheye view synthesis I_tt' = I_t'< Phi(T_tt' Phi^-1(p, D)) > with bilinear sampling.

Two routes to Phi^-1, chosen by `route`:

- `ray-table` (default): every fisheye pixel p is unprojected through a unit-ray table solved
  once, exactly, from the calibration (the calibration is fixed, so the inverse of the
  distortion polynomial costs nothing per step): P = D(p) * ray(p), with ray = (x/z, y/z, 1)
  since D is z-depth. The loss lives on the fisheye grid itself, edges included.
- `rectified` (the paper's Sec. 3.1): a virtual pinhole camera K' with 0.8 x K's focal length
  and the same principal point and size; its pixel grid q is pushed through Eq. 1 once to find
  where it falls in the fisheye image, the network depth is resampled there into the rectified
  depth D-hat(q), and P = D-hat(q) K'^-1 q. The target and identity images are resampled onto
  the same grid, so the loss lives on the rectified grid; grid points that land outside the
  fisheye image are invalid.

Either way the 3D points are moved by T (source_from_target) and projected with Eq. 1 into the
source frame, where I_t' is sampled bilinearly.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.nn import functional as F

from .camera import KannalaBrandt

ROUTES = ("ray-table", "rectified")
RECTIFIED_FOCAL_SCALE = 0.8


class ViewSynthesis(torch.nn.Module):
    def __init__(self, camera: KannalaBrandt, route: str = "ray-table",
                 rectified_focal_scale: float = RECTIFIED_FOCAL_SCALE) -> None:
        super().__init__()
        if route not in ROUTES:
            raise ValueError(f"route must be one of {ROUTES}, found {route!r}")
        self.camera = camera
        self.route = route
        h, w = camera.height_px, camera.width_px
        if route == "ray-table":
            rays, valid = camera.z_plane_rays()
            rays = np.where(valid[..., None], rays, 0.0)
            self.register_buffer("rays", torch.from_numpy(rays.reshape(-1, 3).T.copy()))
            self.register_buffer("target_valid", torch.from_numpy(valid.reshape(1, 1, h, w)))
            self.register_buffer("resample_grid", torch.zeros(0))
        else:
            fx = camera.fx_px * rectified_focal_scale
            fy = camera.fy_px * rectified_focal_scale
            v, u = np.mgrid[0:h, 0:w].astype(np.float64)
            rays = np.stack([(u - camera.cx_px) / fx, (v - camera.cy_px) / fy, np.ones_like(u)], -1)
            pixels, valid = camera.project(torch.from_numpy(rays))
            grid = camera.pixels_to_grid(pixels).float()
            self.register_buffer("rays", torch.from_numpy(rays.reshape(-1, 3).T.astype(np.float32)))
            self.register_buffer("target_valid", valid.view(1, 1, h, w))
            self.register_buffer("resample_grid", grid.unsqueeze(0))

    def to_loss_grid(self, image: torch.Tensor) -> torch.Tensor:
        """A fisheye-grid map [B,C,H,W] as seen on the grid the loss lives on."""
        if self.route == "ray-table":
            return image
        grid = self.resample_grid.expand(image.shape[0], -1, -1, -1)
        return F.grid_sample(image, grid, mode="bilinear", padding_mode="border",
                             align_corners=False)

    def forward(self, source: torch.Tensor, depth: torch.Tensor,
                source_from_target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """source [B,C,H,W], target depth [B,1,H,W] (z-depth, fisheye grid), T [B,4,4] ->
        the synthesised target on the loss grid [B,C,H,W] and its validity [B,1,H,W]."""
        b = depth.shape[0]
        h, w = self.camera.height_px, self.camera.width_px
        depth_on_grid = self.to_loss_grid(depth)  # D-hat on the rectified route
        points = depth_on_grid.view(b, 1, -1) * self.rays.unsqueeze(0)  # [B,3,HW]
        rotation = source_from_target[:, :3, :3]
        translation = source_from_target[:, :3, 3:]
        moved = rotation @ points + translation
        pixels, valid = self.camera.project(moved.transpose(1, 2))  # [B,HW,2], [B,HW]
        grid = self.camera.pixels_to_grid(pixels).view(b, h, w, 2)
        warped = F.grid_sample(source, grid, mode="bilinear", padding_mode="border",
                               align_corners=False)
        valid = valid.view(b, 1, h, w) & self.target_valid
        return warped, valid
