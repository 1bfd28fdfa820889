import math

import pytest
import torch

from fisheye_distill import losses


def pair(left: float, right: float) -> torch.Tensor:
    """A 1x1x2x2 map whose rows are [left, right] (top and bottom rows equal, so the top-
    neighbour term sees equal pairs only)."""
    return torch.tensor([[[[left, right], [left, right]]]])


def softplus(x: float) -> float:
    return math.log1p(math.exp(x))


@pytest.mark.parametrize(
    "teacher_right, expected_left_term",
    [
        # Teacher: right pixel farther (2.0 > 1.1 * 1.0): log(1 + exp(-(D_r - D_l))).
        (2.0, softplus(-(3.0 - 5.0))),
        # Teacher: right pixel nearer (0.5 < 0.9 * 1.0): log(1 + exp(D_r - D_l)).
        (0.5, softplus(3.0 - 5.0)),
        # Teacher: within the gap (1.0 <= 1.05 <= 1.1): |D_r - D_l|.
        (1.05, abs(3.0 - 5.0)),
    ],
)
def test_ordinal_branches(teacher_right, expected_left_term):
    student = pair(5.0, 3.0)
    teacher = pair(1.0, teacher_right)
    # Top-neighbour pairs: identical rows -> teacher within the gap, student equal -> 0.
    got = losses.ordinal_loss(student, teacher)
    assert got.item() == pytest.approx(expected_left_term, rel=1e-6)


def test_ordinal_top_neighbour():
    student = torch.tensor([[[[1.0, 1.0], [4.0, 4.0]]]])
    teacher = torch.tensor([[[[1.0, 1.0], [3.0, 3.0]]]])  # bottom farther by the teacher
    assert losses.ordinal_loss(student, teacher).item() == pytest.approx(softplus(-3.0), rel=1e-6)


def test_ordinal_ignores_invalid_teacher():
    student = pair(5.0, 3.0)
    teacher = pair(1.0, float("nan"))
    assert losses.ordinal_loss(student, teacher).item() == pytest.approx(0.0, abs=1e-7)


def test_teacher_pseudo_depth_is_positive_and_reverses_order():
    teacher = torch.tensor([[[[-0.2, 0.1], [0.4, float("nan")]]]])
    depth = losses.teacher_pseudo_depth(teacher)
    finite = depth[torch.isfinite(depth)]
    assert (finite > 0).all()
    assert depth[0, 0, 0, 0] > depth[0, 0, 0, 1] > depth[0, 0, 1, 0]  # larger disparity: nearer
    assert depth[0, 0, 0, 0].item() == pytest.approx(1 / losses.TEACHER_MIN_DISPARITY)


@pytest.mark.parametrize("which", ["student", "teacher"])
def test_scale_invariant_loss_ignores_scale_and_shift(which):
    g = torch.Generator().manual_seed(0)
    student = torch.rand(2, 1, 8, 12, generator=g) + 0.1
    teacher = torch.rand(2, 1, 8, 12, generator=g)
    teacher[0, 0, 0, :3] = float("nan")
    base = losses.scale_invariant_loss(student, teacher)
    if which == "student":
        moved = losses.scale_invariant_loss(3.7 * student + 0.8, teacher)
    else:
        moved = losses.scale_invariant_loss(student, 0.25 * teacher - 1.3)
    assert base.item() > 0.1
    assert moved.item() == pytest.approx(base.item(), rel=1e-4)
    assert losses.scale_invariant_loss(student, 2 * student + 1).item() == pytest.approx(0, abs=1e-5)


def test_smoothness_zero_on_constant_map():
    image = torch.rand(2, 1, 16, 24)
    disparity = torch.full((2, 1, 16, 24), 0.37)
    assert losses.smoothness_loss(disparity, image).item() == 0.0


def test_photometric_zero_on_identical_images():
    image = torch.rand(1, 1, 16, 24)
    assert losses.photometric_error(image, image).abs().max().item() < 1e-6


def test_auto_mask_prefers_identity_when_it_is_better():
    target = torch.rand(1, 1, 8, 8)
    bad_warp = torch.rand(1, 1, 8, 8)
    valid = torch.ones(1, 1, 8, 8, dtype=torch.bool)
    loss = losses.min_reprojection_loss(target, [bad_warp], [valid], [target.clone()], valid)
    assert loss.item() < 1e-4


def test_decay_is_stepwise():
    w = losses.distillation_weight
    assert w(0) == 1.0 and w(9_999) == 1.0
    assert w(10_000) == pytest.approx(0.9**2)
    assert w(25_000) == pytest.approx(0.9**4)
    assert w(25_000, decay=False, initial=0.3) == 0.3


def test_near_emphasis_weighs_the_teachers_near_pixels_up():
    # The teacher's disparity: a far wall (0.2) and a near box (1.0) in the right quarter.
    teacher = torch.full((1, 1, 8, 16), 0.2)
    teacher[..., 12:] = 1.0
    near_error, far_error = teacher.clone(), teacher.clone()
    near_error[0, 0, 0:4, 12:14] += 0.3
    far_error[0, 0, 0:4, 2:4] += 0.3
    plain_near, plain_far = (losses.scale_invariant_loss(x, teacher).item()
                             for x in (near_error, far_error))
    near, far = (losses.scale_invariant_loss(x, teacher, near_emphasis=1.0).item()
                 for x in (near_error, far_error))
    assert losses.scale_invariant_loss(teacher, teacher, near_emphasis=1.0).item() == 0.0
    assert plain_near > 0 and plain_far > 0
    # The same error counts more on the near box than without the emphasis.
    assert near / far > 1.5 * (plain_near / plain_far)


def test_gamma_matched_teacher_undoes_a_bent_range():
    g = torch.Generator().manual_seed(3)
    student = torch.rand(2, 1, 12, 16, generator=g) * 2 + 0.2  # disparity
    unit = (student - student.amin(dim=(2, 3), keepdim=True)) / (
        student.amax(dim=(2, 3), keepdim=True) - student.amin(dim=(2, 3), keepdim=True))
    teacher = 2.5 * unit ** 1.5 + 0.3  # bent, scaled and shifted
    teacher[0, 0, 0, :4] = float("nan")
    matched = losses.gamma_matched_teacher(student, teacher)
    assert torch.isnan(matched[0, 0, 0, :4]).all() and torch.isfinite(matched[1]).all()
    bent = losses.scale_invariant_loss(student, teacher).item()
    fixed = losses.scale_invariant_loss(student, matched).item()
    assert bent > 0.1 and fixed < 0.25 * bent


def test_squared_scale_invariant_loss_weighs_large_errors():
    """ssimse: the mean of the squared normalised differences; zero for a teacher that is the
    student up to scale and shift; one pixel far off pulls harder than under ssimae."""
    torch.manual_seed(0)
    student = torch.rand(2, 1, 8, 8) + 0.5
    same = 3.0 * student - 0.2
    assert float(losses.scale_invariant_loss(student, same, penalty="mse")) < 1e-10
    teacher = torch.rand(2, 1, 8, 8)
    valid = torch.isfinite(teacher)
    diff = (losses.median_mad_normalise(student, valid)
            - losses.median_mad_normalise(teacher, valid))
    torch.testing.assert_close(losses.scale_invariant_loss(student, teacher, penalty="mse"),
                               (diff * diff).mean())
    # One pixel of the student pushed far off: its gradient share grows with its error.
    far = student.clone()
    far[0, 0, 3, 3] = 20.0
    shares = {}
    for penalty in ("mae", "mse"):
        x = far.clone().requires_grad_(True)
        losses.scale_invariant_loss(x, teacher, penalty=penalty).backward()
        g = x.grad.abs()
        shares[penalty] = float(g[0, 0, 3, 3] / g.sum())
    assert shares["mse"] > 2 * shares["mae"]
    try:
        losses.scale_invariant_loss(student, teacher, penalty="huber")
    except ValueError:
        return
    raise AssertionError("an unknown penalty was accepted")
