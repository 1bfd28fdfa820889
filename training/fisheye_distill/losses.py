"""The FisheyeDistill losses (paper Sec. 3.2-3.3, 5.1).

L = L_ph + w_sm L_sm + w_od L_od + w_sd L_sd, each averaged over the 4 scales.

Which quantity each loss compares, and why:
- L_ph compares intensities (the target against the view synthesised from the student's
  z-depth D and the pose): geometry needs metric-like depth, not disparity.
- L_sm acts on the mean-normalised inverse depth d* = d / mean(d) (d = a s + b, the student's
  disparity), as the paper says: normalising removes the incentive to shrink d overall.
- L_od compares the student's depth D = 1/(a s + b) between neighbours, as the paper's Eq. 5
  writes it (D^MONO); the ratio tests use the teacher as a positive pseudo-depth (see
  `teacher_pseudo_depth`).
- L_sd compares disparities, the student's d and the teacher's (relative inverse depth, MiDaS's
  output space), each normalised by median and mean absolute deviation: the teacher is only
  known up to a scale and a shift *in inverse depth*, so that is where the normalisation is
  meaningful. (d and s are affinely related, so normalising either gives the same result.)
"""

from __future__ import annotations

import math

import torch
from torch.nn import functional as F

SSIM_WEIGHT = 0.85
SMOOTHNESS_WEIGHT = 1e-3
ORDINAL_ALPHA = 1.1
ORDINAL_BETA = 0.9
DECAY_BASE = 0.9
DECAY_PERIOD_STEPS = 10_000
# Teacher disparity, min-max normalised, is mapped to [TEACHER_MIN_DISPARITY, 1]: a positive
# pseudo-disparity spanning a 20:1 depth range (0.5-10 m indoors), so the ratio tests are defined.
TEACHER_MIN_DISPARITY = 0.05


def ssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Per-pixel SSIM on 3x3 reflection-padded windows (Monodepth2's form)."""
    c1, c2 = 0.01**2, 0.03**2
    x = F.pad(x, (1, 1, 1, 1), mode="reflect")
    y = F.pad(y, (1, 1, 1, 1), mode="reflect")
    mu_x = F.avg_pool2d(x, 3, 1)
    mu_y = F.avg_pool2d(y, 3, 1)
    sigma_x = F.avg_pool2d(x * x, 3, 1) - mu_x**2
    sigma_y = F.avg_pool2d(y * y, 3, 1) - mu_y**2
    sigma_xy = F.avg_pool2d(x * y, 3, 1) - mu_x * mu_y
    n = (2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2)
    d = (mu_x**2 + mu_y**2 + c1) * (sigma_x + sigma_y + c2)
    return (n / d).clamp(-1.0, 1.0)


def photometric_error(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """rho = 0.85 (1 - SSIM) / 2 + 0.15 |I - I'|, mean over channels: [B,1,H,W]."""
    l1 = (predicted - target).abs().mean(1, keepdim=True)
    structural = ((1 - ssim(predicted, target)) / 2).mean(1, keepdim=True)
    return SSIM_WEIGHT * structural + (1 - SSIM_WEIGHT) * l1


INVALID_ERROR = 1e3


def min_reprojection_loss(
    target: torch.Tensor,
    warped: list[torch.Tensor],
    warped_valid: list[torch.Tensor],
    identity: list[torch.Tensor],
    target_valid: torch.Tensor,
) -> torch.Tensor:
    """Per-pixel minimum over sources t' of rho(I_t, I_tt'), with auto-masking: the unwarped
    sources' errors join the minimum (plus tiny noise to break ties), so pixels that look the
    same without any motion (static scene, or objects moving with the camera) contribute no
    gradient. A warp that leaves the source image is not a candidate at that pixel."""
    candidates = []
    for source in identity:
        err = photometric_error(source, target)
        candidates.append(err + 1e-5 * torch.randn_like(err))
    for image, valid in zip(warped, warped_valid):
        err = photometric_error(image, target)
        candidates.append(torch.where(valid, err, torch.full_like(err, INVALID_ERROR)))
    best, _ = torch.cat(candidates, dim=1).min(dim=1, keepdim=True)
    mask = target_valid.expand_as(best)
    return best[mask].mean()


def smoothness_loss(disparity: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Edge-aware smoothness |dx d*| e^-|dx I| + |dy d*| e^-|dy I| on d* = d / mean(d)."""
    d = disparity / (disparity.mean(dim=(2, 3), keepdim=True) + 1e-7)
    dx = (d[:, :, :, :-1] - d[:, :, :, 1:]).abs()
    dy = (d[:, :, :-1, :] - d[:, :, 1:, :]).abs()
    ix = (image[:, :, :, :-1] - image[:, :, :, 1:]).abs().mean(1, keepdim=True)
    iy = (image[:, :, :-1, :] - image[:, :, 1:, :]).abs().mean(1, keepdim=True)
    return (dx * torch.exp(-ix)).mean() + (dy * torch.exp(-iy)).mean()


def teacher_pseudo_depth(teacher: torch.Tensor) -> torch.Tensor:
    """The teacher (relative inverse depth, arbitrary scale and shift, possibly <= 0) as a
    positive pseudo-depth for the ordinal ratio tests: per image, min-max normalise over the
    valid pixels, map to a disparity in [0.05, 1], invert. NaN stays NaN."""
    b = teacher.shape[0]
    flat = teacher.reshape(b, -1)
    valid = torch.isfinite(flat)
    lo = torch.where(valid, flat, torch.full_like(flat, math.inf)).min(1).values
    hi = torch.where(valid, flat, torch.full_like(flat, -math.inf)).max(1).values
    span = (hi - lo).clamp_min(1e-12)
    unit = (flat - lo[:, None]) / span[:, None]
    disparity = TEACHER_MIN_DISPARITY + (1 - TEACHER_MIN_DISPARITY) * unit
    return (1.0 / disparity).view_as(teacher)


def median_normalised(depth: torch.Tensor) -> torch.Tensor:
    """Depth over its per-image median (the median held fixed): the ordinal term then acts on
    relative depth, so its strength does not depend on the student's arbitrary monocular
    scale (on raw depth, D ~ 0.2 at initialisation made it a hundredth of the others)."""
    median = depth.detach().flatten(1).median(dim=1).values.clamp_min(1e-6)
    return depth / median.view(-1, 1, 1, 1)


def ordinal_loss(student_depth: torch.Tensor, teacher_depth: torch.Tensor,
                 alpha: float = ORDINAL_ALPHA, beta: float = ORDINAL_BETA) -> torch.Tensor:
    """L_od = L_l + L_t (Eq. 5): for each pixel (i, j) and its left neighbour (i-1, j), and
    likewise its top neighbour, with D the student's depth and T the teacher's pseudo-depth:
      T_ij > alpha T_n  -> log(1 + exp(-D_ij + D_n))   (teacher: farther; push D_ij up)
      T_ij < beta  T_n  -> log(1 + exp( D_ij - D_n))   (teacher: nearer; push D_ij down)
      otherwise         -> |D_ij - D_n|                 (teacher: same; smooth)
    Each of L_l, L_t is the mean over the pairs where both teacher values are finite."""
    total = student_depth.new_zeros(())
    for axis in (3, 2):  # left neighbour (along width), then top neighbour (along height)
        n = student_depth.shape[axis]
        d_here = student_depth.narrow(axis, 1, n - 1)
        d_there = student_depth.narrow(axis, 0, n - 1)
        t_here = teacher_depth.narrow(axis, 1, n - 1)
        t_there = teacher_depth.narrow(axis, 0, n - 1)
        valid = torch.isfinite(t_here) & torch.isfinite(t_there)
        t_here = torch.nan_to_num(t_here)
        t_there = torch.nan_to_num(t_there)
        diff = d_here - d_there
        farther = t_here > alpha * t_there
        nearer = t_here < beta * t_there
        loss = torch.where(farther, F.softplus(-diff),
                           torch.where(nearer, F.softplus(diff), diff.abs()))
        if valid.any():
            total = total + loss[valid].mean()
    return total


def median_mad_normalise(x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """(x - median(x)) / mean(|x - median(x)|) per image over the valid pixels (MiDaS's
    scale-and-shift-invariant normalisation); invalid pixels come out as 0."""
    out = torch.zeros_like(x)
    for i in range(x.shape[0]):
        values = x[i][valid[i]]
        if values.numel() == 0:
            continue
        median = values.median()
        scale = (values - median).abs().mean().clamp_min(1e-8)
        out[i] = torch.where(valid[i], (x[i] - median) / scale, torch.zeros_like(x[i]))
    return out


# The exponents `gamma_matched_teacher` tries: 0.55..1.8, log-spaced (the stand-in teacher's
# per-image gamma is 0.6..1.6, docs/dataset.md; a real relative-depth teacher bends its range too).
TEACHER_GAMMAS = tuple(math.exp(math.log(0.55) + i * (math.log(1.8) - math.log(0.55)) / 12)
                       for i in range(13))


def gamma_matched_teacher(student_disparity: torch.Tensor, teacher: torch.Tensor,
                          gammas: tuple[float, ...] = TEACHER_GAMMAS) -> torch.Tensor:
    """The teacher bent, per image, to the student's shape: u = the teacher's valid values
    min-max normalised to [0, 1], and of u^g over `gammas` the one whose median/MAD-normalised
    values are closest (mean absolute difference) to the student's (detached). The distillation
    terms normalise scale and shift away but not a bend of the range, so a teacher whose range is
    bent differently in every image pulls every smooth surface back and forth; matched, what is
    left of the difference is structure (objects, edges) rather than the bend. NaN stays NaN."""
    out = torch.full_like(teacher, math.nan)
    valid = torch.isfinite(teacher)
    student = student_disparity.detach()
    for i in range(teacher.shape[0]):
        m = valid[i]
        if not m.any():
            continue
        t = teacher[i][m]
        span = (t.max() - t.min()).clamp_min(1e-12)
        u = (t - t.min()) / span
        d = student[i][m]
        d = (d - d.median()) / (d - d.median()).abs().mean().clamp_min(1e-8)
        best, best_cost = u, math.inf
        for g in gammas:
            v = u ** g
            v_norm = (v - v.median()) / (v - v.median()).abs().mean().clamp_min(1e-8)
            cost = float((v_norm - d).abs().mean())
            if cost < best_cost:
                best, best_cost = v, cost
        out[i][m] = best
    return out


SID_PENALTIES = ("mae", "mse")


def scale_invariant_loss(student_disparity: torch.Tensor, teacher: torch.Tensor,
                         near_emphasis: float = 0.0, penalty: str = "mae") -> torch.Tensor:
    """L_sd = mean |norm(d_student) - norm(teacher)| over pixels where the teacher is finite
    (MiDaS's ssimae), or with `penalty = "mse"` the mean of the squared differences (MiDaS's
    ssimse): every pixel then pulls in proportion to its error instead of equally, so the few
    pixels far off (an arm the student puts at the wall behind it, a table's edge) weigh more
    than the many nearly right ones of the room's faces.
    With `near_emphasis` k > 0 it is a weighted mean, each pixel weighing 1 + k max(0, t) with
    t = norm(teacher): the pixels the teacher sees nearer than the image's median (furniture,
    arms, the near floor and walls) count up to several times more than the far room, which
    otherwise holds most pixels and most of the loss."""
    if penalty not in SID_PENALTIES:
        raise ValueError(f"penalty must be one of {SID_PENALTIES}, found {penalty!r}")
    valid = torch.isfinite(teacher)
    s = median_mad_normalise(student_disparity, valid)
    t = median_mad_normalise(torch.nan_to_num(teacher), valid)
    error = (s - t).abs()[valid]
    if penalty == "mse":
        error = error * error
    if near_emphasis <= 0.0:
        return error.mean()
    weight = 1.0 + near_emphasis * t[valid].clamp_min(0.0)
    return (weight * error).sum() / weight.sum()


def distillation_weight(step: int, initial: float = 1.0, base: float = DECAY_BASE,
                        period_steps: int = DECAY_PERIOD_STEPS, decay: bool = True) -> float:
    """w = w0 * s with s = base^(2 lambda), lambda = steps / period, applied every `period`
    steps (so lambda is the whole number of periods done)."""
    if not decay:
        return initial
    lam = step // period_steps
    return initial * base ** (2 * lam)


GRADIENT_SCALES = 4


def gradient_matching_loss(student_disparity: torch.Tensor, teacher: torch.Tensor,
                           scales: int = GRADIENT_SCALES) -> torch.Tensor:
    """MiDaS's multi-scale gradient matching on the scale-and-shift normalised disparities:
    R = norm(d_student) - norm(teacher); at each of `scales` resolutions (every 2^k-th pixel),
    mean |dx R| + |dy R| over the pairs where the teacher is finite. L_sd compares the values,
    which a smooth map close to the average room already matches for most pixels; this term
    compares the differences between neighbours, so it is carried by the teacher's edges and
    slopes: the objects."""
    valid = torch.isfinite(teacher)
    residual = (median_mad_normalise(student_disparity, valid)
                - median_mad_normalise(torch.nan_to_num(teacher), valid))
    mask = valid.to(residual.dtype)
    total = residual.new_zeros(())
    for k in range(scales):
        step = 2**k
        r = residual[:, :, ::step, ::step]
        m = mask[:, :, ::step, ::step]
        mx = m[:, :, :, 1:] * m[:, :, :, :-1]
        my = m[:, :, 1:, :] * m[:, :, :-1, :]
        gx = (r[:, :, :, 1:] - r[:, :, :, :-1]).abs() * mx
        gy = (r[:, :, 1:, :] - r[:, :, :-1, :]).abs() * my
        count = (mx.sum() + my.sum()).clamp_min(1.0)
        total = total + (gx.sum() + gy.sum()) / count
    return total / scales
