import numpy as np
import torch

from conftest import REPO_ROOT
from fisheye_distill.camera import KannalaBrandt
from fisheye_distill import losses
from fisheye_distill.networks import sigmoid_to_depth
from fisheye_distill.train import Batch, FrozenBatchNormError, Settings, Trainer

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
    trainer = Trainer(Settings(width_px=96, height_px=64, lr=1e-3, poses="posenet"), camera)
    first = trainer.train_step(batch)["total"]
    for _ in range(4):
        last = trainer.train_step(batch)["total"]
    assert np.isfinite(first) and last < first


def test_frozen_batchnorm_keeps_statistics(tmp_path):
    camera, batch = tiny_batch()
    Trainer(Settings(width_px=96, height_px=64), camera).save(tmp_path / "init.pt")
    trainer = Trainer(Settings(width_px=96, height_px=64, freeze_bn=True, poses="posenet"), camera,
                      init=tmp_path / "init.pt")
    before = trainer.depth.encoder.encoder.bn1.running_mean.clone()
    trainer.train_step(batch)
    assert torch.equal(before, trainer.depth.encoder.encoder.bn1.running_mean)
    assert not trainer.depth.encoder.encoder.bn1.weight.requires_grad


def test_frozen_batchnorm_from_scratch_is_refused():
    """From scratch every residual branch's last BN gain is 0: frozen, it would stay 0."""
    camera, _ = tiny_batch()
    try:
        Trainer(Settings(width_px=96, height_px=64, freeze_bn=True, poses="posenet"), camera)
    except FrozenBatchNormError:
        return
    raise AssertionError("freeze_bn without --init was accepted")


def test_frozen_batchnorm_from_a_checkpoint_keeps_its_gains(tmp_path):
    camera, batch = tiny_batch()
    warm = Trainer(Settings(width_px=96, height_px=64, lr=1e-3, poses="posenet"), camera)
    for _ in range(2):
        warm.train_step(batch)
    warm.save(tmp_path / "warm.pt")
    gain = warm.depth.encoder.encoder.layer1[0].bn2.weight.detach().clone()
    assert gain.abs().max() > 0  # trained away from the zero init
    frozen = Trainer(Settings(width_px=96, height_px=64, freeze_bn=True, poses="posenet"), camera,
                     init=tmp_path / "warm.pt")
    frozen.train_step(batch)
    assert torch.equal(gain, frozen.depth.encoder.encoder.layer1[0].bn2.weight)


def test_dataset_poses_train_without_the_pose_network():
    torch.manual_seed(0)
    camera, batch = tiny_batch()
    batch.poses = [torch.eye(4)[None], torch.eye(4)[None]]
    trainer = Trainer(Settings(width_px=96, height_px=64, lr=1e-3, poses="dataset"), camera)
    pose_before = [p.detach().clone() for p in trainer.pose.parameters()]
    first = trainer.train_step(batch)["total"]
    for _ in range(4):
        last = trainer.train_step(batch)["total"]
    assert np.isfinite(first) and last < first
    assert all(torch.equal(a, b) for a, b in zip(pose_before, trainer.pose.parameters()))


def test_the_untrained_student_starts_at_the_initial_depth():
    camera, batch = tiny_batch()
    trainer = Trainer(Settings(width_px=96, height_px=64, initial_depth_m=2.5), camera)
    with torch.no_grad():
        depth = sigmoid_to_depth(trainer.depth(batch.target)[0])
    assert 1.5 < float(depth.median()) < 4.0


def test_resume_continues_the_optimizer_and_the_step(tmp_path):
    camera, batch = tiny_batch()
    settings = Settings(width_px=96, height_px=64, lr=1e-3, poses="posenet")
    torch.manual_seed(0)
    straight = Trainer(settings, camera)
    for _ in range(3):
        straight.train_step(batch)
    torch.manual_seed(0)
    first = Trainer(settings, camera)
    for _ in range(2):
        first.train_step(batch)
    first.save(tmp_path / "student.pt", sampler_state=["state"])
    resumed = Trainer(settings, camera)
    assert resumed.load(tmp_path / "student.pt") == ["state"]
    assert resumed.step == 2
    resumed.train_step(batch)
    # The photometric auto-mask draws noise, so the runs agree closely, not bit for bit.
    for a, b in zip(straight.depth.parameters(), resumed.depth.parameters()):
        assert torch.allclose(a, b, atol=1e-4)


def test_ordinal_loss_does_not_depend_on_the_depth_scale():
    torch.manual_seed(1)
    depth = torch.rand(2, 1, 8, 8) + 0.5
    teacher = losses.teacher_pseudo_depth(torch.rand(2, 1, 8, 8))
    small = losses.ordinal_loss(losses.median_normalised(0.2 * depth), teacher)
    large = losses.ordinal_loss(losses.median_normalised(5.0 * depth), teacher)
    assert torch.allclose(small, large, atol=1e-5)


def test_channels_last_is_the_same_step():
    """The channels-last layout changes the speed, not the function: the same losses and the
    same gradients, to float rounding."""
    camera, batch = tiny_batch()
    runs = []
    for channels_last in (False, True):
        torch.manual_seed(0)
        trainer = Trainer(Settings(width_px=96, height_px=64, poses="posenet",
                                   channels_last=channels_last), camera)
        trainer.train_mode()
        parts = trainer.losses(batch)
        parts["total"].backward()
        runs.append(({k: float(v) for k, v in parts.items()},
                     {n: p.grad for n, p in trainer.depth.named_parameters()},
                     trainer.depth.encoder.encoder.conv1.weight))
    (plain, plain_grads, _), (last, last_grads, weight) = runs
    assert weight.is_contiguous(memory_format=torch.channels_last)
    for key in ("ph", "sm", "sd", "total"):
        assert abs(plain[key] - last[key]) <= 1e-4 * max(1.0, abs(plain[key])), key
    for name, grad in plain_grads.items():
        error = float((last_grads[name] - grad).norm())
        assert error <= 1e-3 * float(grad.norm()) + 1e-9, name
