import numpy as np
import torch

from conftest import REPO_ROOT
from fisheye_distill.camera import KannalaBrandt
from fisheye_distill.train import Batch, Settings, Trainer

FIXTURE = REPO_ROOT / "tests/fixtures/training/snippet.npz"


def tiny_batch() -> tuple[KannalaBrandt, Batch]:
    """The fixture's frames at 96x64, with a teacher made from the ground truth the way the
    stand-in teacher is (inverse depth, scaled and shifted)."""
    data = np.load(FIXTURE)
    c = data["camera"]
    camera = KannalaBrandt(*c[:4], tuple(c[4:8]), int(c[8]), int(c[9])).resized(96, 64)

    def frame(a: np.ndarray) -> torch.Tensor:
        t = torch.from_numpy(a.astype(np.float32))[None, None]
        return torch.nn.functional.interpolate(t, size=(64, 96), mode="area")

    target = frame(data["target"]) / 255
    source = frame(data["source"]) / 255
    teacher = 2.0 / frame(data["target_depth_m"]) - 0.1
    return camera, Batch(target, [source, source.flip(3)], teacher)


def test_a_few_steps_lower_the_loss():
    torch.manual_seed(0)
    camera, batch = tiny_batch()
    trainer = Trainer(Settings(width_px=96, height_px=64, lr=1e-3), camera)
    first = trainer.train_step(batch)["total"]
    for _ in range(4):
        last = trainer.train_step(batch)["total"]
    assert np.isfinite(first) and last < first


def test_frozen_batchnorm_keeps_statistics():
    camera, batch = tiny_batch()
    trainer = Trainer(Settings(width_px=96, height_px=64, freeze_bn=True), camera)
    before = trainer.depth.encoder.encoder.bn1.running_mean.clone()
    trainer.train_step(batch)
    assert torch.equal(before, trainer.depth.encoder.encoder.bn1.running_mean)
    assert not trainer.depth.encoder.encoder.bn1.weight.requires_grad
