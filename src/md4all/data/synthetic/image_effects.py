"""Image-space effects of the synthetic cameras: blur, bloom, lens and smeared droplets, rain
streaks and the gamma to uint8 conversion. Images are ``[3,H,W]`` float tensors on the CPU; the
image-space translators (:mod:`md4all.translation.image`) reuse them."""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from md4all.data.synthetic.textures import smoothstep


def _gauss_kernel(sigma: float) -> Tensor:
    radius = max(1, int(math.ceil(3 * sigma)))
    x = torch.arange(-radius, radius + 1, dtype=torch.float32)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def blur(img: Tensor, sigma_x: float, sigma_y: float | None = None) -> Tensor:
    """Separable Gaussian blur of ``[C,H,W]`` with replicate borders (sigma 0 = identity)."""
    sigma_y = sigma_x if sigma_y is None else sigma_y
    out = img[None]
    c = img.shape[0]
    if sigma_x > 0:
        k = _gauss_kernel(sigma_x)
        pad = len(k) // 2
        out = F.conv2d(
            F.pad(out, (pad, pad, 0, 0), mode="replicate"),
            k.view(1, 1, 1, -1).expand(c, 1, 1, -1),
            groups=c,
        )
    if sigma_y > 0:
        k = _gauss_kernel(sigma_y)
        pad = len(k) // 2
        out = F.conv2d(
            F.pad(out, (0, 0, pad, pad), mode="replicate"),
            k.view(1, 1, -1, 1).expand(c, 1, -1, 1),
            groups=c,
        )
    return out[0]


def to_uint8(img: Tensor, gamma: float) -> np.ndarray:
    """Linear ``[3,H,W]`` -> ``[H,W,3]`` uint8 after gamma."""
    out = img.clamp(0.0, 1.0) ** (1.0 / gamma)
    return (out * 255.0 + 0.5).to(torch.uint8).permute(1, 2, 0).contiguous().numpy()


def lens_droplets(img: Tensor, drops: Tensor, frame: int) -> Tensor:
    """Persistent refracting droplets ``[D,4]`` (u, v in [0,1], radius px, drift px/frame):
    inside each drop the scene appears inverted and magnified, with a dark rim."""
    _, h, w = img.shape
    if drops.shape[0] == 0:
        return img
    cu = drops[:, 0] * w
    cv = torch.remainder(drops[:, 1] * h + drops[:, 3] * frame, h * 1.2) - 0.1 * h
    rad = drops[:, 2]
    vv, uu = torch.meshgrid(
        torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij"
    )
    du = uu[None] - cu[:, None, None]
    dv = vv[None] - cv[:, None, None]
    dist = torch.sqrt(du**2 + dv**2) / rad[:, None, None]
    alpha = smoothstep(1.0, 0.8, dist)
    a, k = alpha.max(0)

    def pick(t: Tensor) -> Tensor:
        return t.gather(0, k[None]).squeeze(0)

    src_u = pick(cu[:, None, None] - 0.7 * du)
    src_v = pick(cv[:, None, None] - 0.7 * dv - 1.2 * rad[:, None, None])
    grid = torch.stack([src_u / (w - 1) * 2 - 1, src_v / (h - 1) * 2 - 1], -1)[None]
    seen = F.grid_sample(
        blur(img, 1.0)[None], grid, mode="bilinear", padding_mode="border", align_corners=True
    )[0]
    rim = 1 - 0.45 * smoothstep(0.55, 0.95, pick(dist))
    return torch.lerp(img, seen * rim * 1.05, a[None])


def smear_droplets(img: Tensor, gen: torch.Generator) -> Tensor:
    """The translator's droplets: a fresh set of soft, vertically stretched blurry blobs."""
    _, h, w = img.shape
    count = int(torch.randint(5, 11, (1,), generator=gen))
    params = torch.rand(count, 3, generator=gen)
    cu, cv = params[:, 0] * w, params[:, 1] * h
    rx = 1.5 + params[:, 2] * 0.035 * w
    vv, uu = torch.meshgrid(
        torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij"
    )
    q = ((uu[None] - cu[:, None, None]) / rx[:, None, None]) ** 2 + (
        (vv[None] - cv[:, None, None]) / (1.8 * rx[:, None, None])
    ) ** 2
    alpha = torch.exp(-q).max(0).values * 0.85
    return torch.lerp(img, blur(img, 2.5) * 1.08 + 0.02, alpha[None])


def rain_streaks(img: Tensor, gen: torch.Generator, count: int, level: float) -> Tensor:
    """Thin rain streaks (slanted 3-9 px segments, splatted and softened) blended towards
    ``level`` over ``[3,H,W]``."""
    _, h, w = img.shape
    if count == 0:
        return img
    p = torch.rand(count, 4, generator=gen)
    length = 3.0 + p[:, 2] * 6.0
    angle = math.radians(100.0) + (p[:, 3] - 0.5) * 0.15
    t = torch.linspace(0.0, 1.0, 19)[None] * length[:, None]  # [S,19] samples along each
    u = (p[:, 0:1] * w + t * torch.cos(angle)[:, None]).round().long()
    v = (p[:, 1:2] * h + t * torch.sin(angle)[:, None]).round().long()
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    mask = torch.zeros(h * w)
    mask[(v * w + u)[inside]] = 1.0
    alpha = blur(mask.view(1, h, w), 0.5) * 0.35
    return torch.lerp(img, torch.full_like(img, level), alpha.clamp(0.0, 1.0))


def bloom(img: Tensor, glare: tuple[float, float, float, float], threshold: float = 0.9) -> Tensor:
    g1, s1, g2, s2 = glare
    if g1 == 0 and g2 == 0:
        return img
    bright = (img - threshold).clamp_min(0.0)
    return img + g1 * blur(bright, s1) + g2 * blur(bright, s2)
