"""The pieces that train for content: an ONNX student back into the network, the gradient
matching term, the input augmentations."""

import numpy as np
import onnx
import pytest
import torch

from fisheye_distill import losses
from fisheye_distill.augment import augment, unflip
from fisheye_distill.export import build_onnx, store_weights_fp16
from fisheye_distill.import_onnx import StudentImportError, restore_batchnorm, student_from_onnx
from fisheye_distill.train import FrozenBatchNormError, Settings, Trainer
from test_export import run_onnx, trained_looking_student
from test_train import tiny_batch


@pytest.mark.parametrize("fp16", [False, True])
def test_an_onnx_student_comes_back_as_the_same_function(tmp_path, fp16):
    student = trained_looking_student()
    model = build_onnx(student, "test", height_px=64, width_px=96)
    if fp16:
        model = store_weights_fp16(model)
    path = tmp_path / "student.onnx"
    path.write_bytes(model.SerializeToString())
    x = np.random.default_rng(0).random((1, 3, 64, 96), dtype=np.float32)
    expected = run_onnx(model, x)
    back = student_from_onnx(path).eval()
    with torch.no_grad():
        found = back(torch.from_numpy(x))[0].numpy()
    assert np.abs(found - expected).max() < 1e-5


def test_restored_batchnorm_keeps_the_function_and_normalises_live(tmp_path):
    path = tmp_path / "student.onnx"
    path.write_bytes(build_onnx(trained_looking_student(), "t", 64, 96).SerializeToString())
    student = student_from_onnx(path)
    frames = torch.from_numpy(np.random.default_rng(1).random((6, 3, 64, 96), dtype=np.float32))
    with torch.no_grad():
        before = student.eval()(frames)[0]
    assert restore_batchnorm(student, frames) == 20  # ResNet18: 17 + 3 downsample BatchNorms
    with torch.no_grad():
        after_eval = student.eval()(frames)[0]
        after_train = student.train()(frames)[0]  # batch statistics = the measured ones
    assert torch.abs(after_eval - before).max() < 1e-4
    assert torch.abs(after_train - before).max() < 1e-4
    bn = student.encoder.encoder.layer1[0].bn1
    assert bn.running_var.min() > 0 and not torch.allclose(bn.weight, torch.ones_like(bn.weight))


def test_an_onnx_init_trains_live_batchnorm_with_restore_bn(tmp_path):
    camera, batch = tiny_batch()
    path = tmp_path / "student.onnx"
    path.write_bytes(build_onnx(trained_looking_student(), "t", 64, 96).SerializeToString())
    with pytest.raises(FrozenBatchNormError, match="not both"):
        Trainer(Settings(width_px=96, height_px=64, poses="posenet", freeze_bn=True,
                         restore_bn=True), camera, init=path)
    trainer = Trainer(Settings(width_px=96, height_px=64, poses="posenet", restore_bn=True,
                               loss_scales=(0,)), camera, init=path)
    trainer.restore_batchnorm(batch.target)
    bn = trainer.depth.encoder.encoder.bn1
    before = bn.running_mean.clone()
    parts = trainer.train_step(batch)
    assert np.isfinite(parts["total"]) and bn.weight.requires_grad
    assert not torch.equal(before, bn.running_mean)  # live statistics move


def test_near_emphasis_and_a_matched_teacher_gamma_train(tmp_path):
    camera, batch = tiny_batch()
    path = tmp_path / "student.onnx"
    path.write_bytes(build_onnx(trained_looking_student(), "t", 64, 96).SerializeToString())
    trainer = Trainer(Settings(width_px=96, height_px=64, poses="posenet", freeze_bn=True,
                               loss_scales=(0,), gradient_weight=1.0, near_emphasis=1.0,
                               match_teacher_gamma=True), camera, init=path)
    parts = trainer.train_step(batch)
    assert all(np.isfinite(parts[k]) for k in ("sd", "gm", "total")) and parts["sd"] > 0


def test_restore_bn_without_an_onnx_init_is_refused():
    camera, _ = tiny_batch()
    with pytest.raises(FrozenBatchNormError, match="restore-bn"):
        Trainer(Settings(width_px=96, height_px=64, poses="posenet", restore_bn=True), camera)


def test_a_file_that_is_not_a_student_is_refused_by_name(tmp_path):
    path = tmp_path / "other.onnx"
    model = build_onnx(trained_looking_student(), "test", height_px=64, width_px=96)
    kept = [i for i in model.graph.initializer if "upconv_2_1" not in i.name]
    del model.graph.initializer[:]
    model.graph.initializer.extend(kept)
    path.write_bytes(model.SerializeToString())
    with pytest.raises(StudentImportError, match="upconv_2_1"):
        student_from_onnx(path)
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(StudentImportError, match="junk.onnx"):
        student_from_onnx(tmp_path / "junk.onnx")


def test_an_onnx_init_needs_frozen_batchnorm(tmp_path):
    camera, batch = tiny_batch()
    path = tmp_path / "student.onnx"
    path.write_bytes(build_onnx(trained_looking_student(), "t", 64, 96).SerializeToString())
    with pytest.raises(FrozenBatchNormError):
        Trainer(Settings(width_px=96, height_px=64, poses="posenet"), camera, init=path)
    trainer = Trainer(Settings(width_px=96, height_px=64, poses="posenet", freeze_bn=True,
                               loss_scales=(0,), gradient_weight=0.5, augment=True),
                      camera, init=path)
    parts = trainer.train_step(batch)
    assert np.isfinite(parts["total"]) and parts["gm"] > 0


def test_gradient_matching_sees_edges_that_values_barely_do():
    """A map without the teacher's step scores about the same as the step-shaped map on the
    value term but much worse on the gradient term."""
    h, w = 32, 48
    ramp = torch.linspace(0.2, 1.0, w).expand(h, w).clone()
    teacher = ramp.clone()
    teacher[8:20, 10:20] += 0.8  # an object in front
    teacher = teacher[None, None]
    right = teacher.clone()
    smooth = ramp[None, None].clone()
    assert losses.gradient_matching_loss(right, teacher) < 1e-6
    assert losses.gradient_matching_loss(smooth, teacher) > 0.01
    # Scale and shift of the student do not matter.
    assert losses.gradient_matching_loss(3 * right + 1, teacher) < 1e-5
    # NaN teacher pixels are left out.
    teacher[..., :4] = float("nan")
    assert torch.isfinite(losses.gradient_matching_loss(smooth, teacher))


def test_augmentation_keeps_range_and_flips_back():
    g = torch.Generator().manual_seed(0)
    image = torch.rand(8, 1, 16, 24)
    out, flipped = augment(image, g)
    assert out.shape == image.shape and out.min() >= 0 and out.max() <= 1
    assert flipped.any() and not flipped.all()
    marker = torch.zeros(8, 1, 16, 24)
    marker[..., 0] = 1.0
    flipped_marker = torch.where(flipped.view(-1, 1, 1, 1), marker.flip(3), marker)
    assert torch.equal(unflip(flipped_marker, flipped), marker)
    # Repeatable from the generator's seed.
    again, _ = augment(image, torch.Generator().manual_seed(0))
    assert torch.equal(out, again)
