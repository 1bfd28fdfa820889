import numpy as np
import pytest
import torch

from conftest import REPO_ROOT
from fisheye_distill.camera import KannalaBrandt
from fisheye_distill.losses import photometric_error
from fisheye_distill.warp import ROUTES, ViewSynthesis

FIXTURE = REPO_ROOT / "tests/fixtures/training/snippet.npz"
# The built-in synthetic camera (configs/synthetic.toml) at the training resolution.
CAMERA = KannalaBrandt(294.0, 294.0, 319.2, 200.4, (-0.013, 0.0021, -0.0005, 3e-5), 640,
                       400).resized(160, 96)


def fixture():
    data = np.load(FIXTURE)
    c = data["camera"]
    camera = KannalaBrandt(*c[:4], tuple(c[4:8]), int(c[8]), int(c[9]))
    as_tensor = lambda a: torch.from_numpy(a.astype(np.float32))[None, None]  # noqa: E731
    return (camera, as_tensor(data["target"]) / 255, as_tensor(data["source"]) / 255,
            as_tensor(data["target_depth_m"]),
            torch.from_numpy(data["source_from_target"]).float()[None])


def test_unprojection_inverts_projection():
    rays, valid = CAMERA.z_plane_rays()
    pixels, projected_valid = CAMERA.project(torch.from_numpy(rays[valid].astype(np.float64)))
    v, u = np.nonzero(valid)
    assert projected_valid.all()
    assert np.abs(pixels.numpy() - np.stack([u, v], 1)).max() < 1e-5  # rays are stored as float32


@pytest.mark.parametrize("route", ROUTES)
def test_identity_pose_reproduces_target(route):
    g = torch.Generator().manual_seed(1)
    image = torch.rand(1, 1, 96, 160, generator=g)
    depth = 0.5 + 3 * torch.rand(1, 1, 96, 160, generator=g)
    synth = ViewSynthesis(CAMERA, route)
    warped, valid = synth(image, depth, torch.eye(4)[None])
    target = synth.to_loss_grid(image)
    assert valid.float().mean() > 0.9
    assert (warped - target)[valid].abs().max().item() < 1e-4


@pytest.mark.parametrize("route", ROUTES)
def test_ground_truth_depth_and_pose_explain_the_source(route):
    camera, target, source, depth, pose = fixture()
    synth = ViewSynthesis(camera, route)
    finite = torch.isfinite(depth)
    warped, valid = synth(source, torch.nan_to_num(depth, nan=1.0), pose)
    valid = valid & (synth.to_loss_grid(finite.float()) > 0.999)
    target_grid = synth.to_loss_grid(target)
    error = photometric_error(warped, target_grid)[valid].mean().item()
    unwarped = photometric_error(synth.to_loss_grid(source), target_grid)[valid].mean().item()
    assert valid.float().mean() > 0.3  # the rest leaves the crop: 8 degrees of yaw
    # The fixture's frames are 6 frames apart: the unwarped error is large, the warp explains
    # almost all of it (what is left: bilinear resampling of the texture, and occlusions).
    assert unwarped > 0.03
    assert error < 0.15 * unwarped
    assert error < 0.01
