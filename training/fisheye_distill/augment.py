"""What the network sees during training, varied the way headset cameras vary: exposure and gain
(brightness, contrast, gamma), sensor noise, motion blur, vignetting, and a left-right flip.

Only the network's input is augmented: the photometric loss compares the original frames, and
the targets (teacher, poses) stay as they are. A flipped input's outputs are flipped back
(`unflip`), so every loss sees the prediction in the original image's geometry; the network
learns a mirror-equivariant map, which the default lens (nearly centred) makes a plausible scene.
Every draw comes from the generator passed in, so a run is repeatable.
"""

from __future__ import annotations

import dataclasses

import torch
from torch.nn import functional as F


@dataclasses.dataclass(frozen=True)
class AugmentSettings:
    flip_p: float = 0.5
    gamma: tuple[float, float] = (0.7, 1.45)
    gain: tuple[float, float] = (0.7, 1.3)
    offset: tuple[float, float] = (-0.06, 0.06)
    noise_p: float = 0.5
    noise_sigma: tuple[float, float] = (0.005, 0.03)
    blur_p: float = 0.3
    # Half-lengths of the blur (odd lengths 2k + 1: 3, 5 or 7 pixels).
    blur_half_px: tuple[int, int] = (1, 3)
    vignette_p: float = 0.5
    vignette: tuple[float, float] = (0.1, 0.45)


def _uniform(generator: torch.Generator, n: int, bounds: tuple[float, float]) -> torch.Tensor:
    lo, hi = bounds
    return lo + (hi - lo) * torch.rand(n, generator=generator)


def augment(image: torch.Tensor, generator: torch.Generator,
            settings: AugmentSettings = AugmentSettings()) -> tuple[torch.Tensor, torch.Tensor]:
    """[B,1,H,W] frames in [0,1] -> (augmented frames, flipped mask [B] bool)."""
    b, _, h, w = image.shape
    x = image.clone()
    # Photometric: x' = gain * x^gamma + offset, per image.
    gamma = _uniform(generator, b, settings.gamma).view(b, 1, 1, 1)
    gain = _uniform(generator, b, settings.gain).view(b, 1, 1, 1)
    offset = _uniform(generator, b, settings.offset).view(b, 1, 1, 1)
    x = gain * x.clamp_min(0.0).pow(gamma) + offset
    # Vignetting: a radial falloff 1 - v (r / r_max)^2 about the image centre.
    yy, xx = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
    r2 = (xx**2 + yy**2) / 2.0
    strength = _uniform(generator, b, settings.vignette)
    strength = torch.where(torch.rand(b, generator=generator) < settings.vignette_p, strength,
                           torch.zeros_like(strength))
    x = x * (1.0 - strength.view(b, 1, 1, 1) * r2)
    # Motion blur: a horizontal or vertical box of 3-7 pixels.
    blurred = torch.rand(b, generator=generator) < settings.blur_p
    for i in torch.nonzero(blurred).flatten().tolist():
        half = int(torch.randint(settings.blur_half_px[0], settings.blur_half_px[1] + 1, (1,),
                                 generator=generator))
        length = 2 * half + 1
        kernel = torch.full((1, 1, 1, length), 1.0 / length)
        if bool(torch.rand(1, generator=generator) < 0.5):
            kernel = kernel.transpose(2, 3)
        pad = (kernel.shape[3] // 2, kernel.shape[3] // 2, kernel.shape[2] // 2,
               kernel.shape[2] // 2)
        x[i:i + 1] = F.conv2d(F.pad(x[i:i + 1], pad, mode="replicate"), kernel)
    # Sensor noise.
    sigma = _uniform(generator, b, settings.noise_sigma)
    sigma = torch.where(torch.rand(b, generator=generator) < settings.noise_p, sigma,
                        torch.zeros_like(sigma))
    x = x + sigma.view(b, 1, 1, 1) * torch.randn(x.shape, generator=generator)
    x = x.clamp(0.0, 1.0)
    flipped = torch.rand(b, generator=generator) < settings.flip_p
    x = torch.where(flipped.view(b, 1, 1, 1), x.flip(3), x)
    return x, flipped


def unflip(output: torch.Tensor, flipped: torch.Tensor) -> torch.Tensor:
    """A network output for flipped inputs back in the original images' geometry."""
    return torch.where(flipped.view(-1, 1, 1, 1), output.flip(3), output)
