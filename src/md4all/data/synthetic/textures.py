"""Procedural textures of the synthetic world: lattice noise, road paint and the albedo and
material flags of every :class:`~md4all.data.synthetic.world.Material` at ray hits."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from md4all.data.synthetic.raycast import Hit, SceneTensors
from md4all.data.synthetic.world import EDGE_LINE_Y, ROAD_HALF_WIDTH, Material


def _hash(ix: Tensor, iy: Tensor, seed: Tensor | int) -> Tensor:
    """Integer lattice hash -> uniform float in [0, 1) (int32 multiply-xorshift; the products
    wrap, deterministically). ``ix``/``iy`` are integer-valued tensors, ``seed`` < 2**31."""
    if isinstance(seed, Tensor):
        seed = (seed & 0x7FFFFFFF).to(torch.int32)
    h = ix.to(torch.int32) * 0x27D4EB2D + iy.to(torch.int32) * 0x165667B1 + seed
    h = (h ^ (h >> 15)) * 0x2C1B3C6D
    h = (h ^ (h >> 12)) * 0x297A2D39
    h = h ^ (h >> 15)
    return (h & 0xFFFFFF).to(torch.float32) * (1.0 / 16777216.0)


def _value_noise(u: Tensor, v: Tensor, seed: Tensor | int) -> Tensor:
    """Smooth value noise in [0, 1] on the unit lattice; all four corners hashed in one call."""
    fu, fv = torch.floor(u), torch.floor(v)
    iu, iv = fu.to(torch.int32), fv.to(torch.int32)
    a, b = u - fu, v - fv
    a = a * a * (3 - 2 * a)
    b = b * b * (3 - 2 * b)
    corners = _hash(
        torch.stack([iu, iu + 1, iu, iu + 1]), torch.stack([iv, iv, iv + 1, iv + 1]), seed
    )
    top = torch.lerp(corners[0], corners[1], a)
    return torch.lerp(top, torch.lerp(corners[2], corners[3], a), b)


def fbm(
    u: Tensor,
    v: Tensor,
    seed: Tensor | int,
    footprint: Tensor,
    scales: Sequence[float],
    weights: Sequence[float],
) -> Tensor:
    """Sum of value-noise octaves ``[N]``, centred on 0.5; octaves finer than the pixel footprint
    fade to their mean (cheap anti-aliasing). All octaves are evaluated in one batch."""
    lam = torch.tensor(scales, dtype=torch.float32)[:, None]
    octave_seed = (7919 * torch.arange(1, len(scales) + 1)[:, None] + seed) & 0x7FFFFFFF
    n = _value_noise(u[None] / lam, v[None] / lam, octave_seed)
    fade = (2.0 - 4.0 * footprint[None] / lam).clamp(0.0, 1.0)
    w = torch.tensor(weights, dtype=torch.float32)[:, None]
    return 0.5 + (w * fade * (n - 0.5)).sum(0)


def _coverage(dist: Tensor, half_width: float | Tensor, footprint: Tensor) -> Tensor:
    """Anti-aliased coverage of a band ``|x| < half_width`` given ``dist = |x|``."""
    return ((half_width - dist) / footprint.clamp_min(1e-4) + 0.5).clamp(0.0, 1.0)


def smoothstep(e0: float, e1: float, x: Tensor) -> Tensor:
    """Hermite step from 0 at ``e0`` to 1 at ``e1`` (``e0 > e1`` gives a falling step)."""
    t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0)
    return t * t * (3 - 2 * t)


def linear_rgb(values: Sequence[float]) -> Tensor:
    """A linear-RGB colour ``(r, g, b)`` as a float32 tensor ``[3]``."""
    return torch.tensor(values, dtype=torch.float32)


@dataclass
class Surface:
    """Material response at hits ``[N]``: linear ``albedo`` ``[N,3]``, window ``glass`` coverage,
    ``window_light`` (emission of lit windows, real night only), ``lamp_face`` (lamp-head
    undersides), ``marking`` coverage, ``wet`` (1 on up-facing surfaces that hold water),
    and ``puddle`` (0..1 standing water)."""

    albedo: Tensor
    glass: Tensor
    window_light: Tensor
    lamp_face: Tensor
    marking: Tensor
    wet: Tensor
    puddle: Tensor


def surface_at(scene: SceneTensors, hit: Hit, fx: float) -> Surface:
    """Albedo and material flags at every hit ``[N]`` (sky entries get zeros); ``fx`` (pixels
    per radian) sets the texture footprint."""
    n = hit.r.shape[0]
    albedo = torch.zeros(n, 3)
    glass, light, lamp_face, marking = (torch.zeros(n) for _ in range(4))
    mat = material_of(scene, hit)
    cos_inc = (hit.normal * hit.direction).sum(-1).abs().clamp_min(0.02)
    footprint = hit.dist / fx / torch.sqrt(cos_inc)
    ctx = _TexContext(scene, hit, footprint, cos_inc)
    for material, fn in _ALBEDO.items():
        idx = torch.nonzero(mat == int(material)).squeeze(1)
        if idx.numel() == 0:
            continue
        res = fn(ctx, idx)
        albedo[idx] = res.albedo
        glass[idx] = res.glass
        light[idx] = res.light
        marking[idx] = res.marking
        if material == Material.LAMP_HEAD:
            lamp_face[idx] = (hit.normal[idx, 2] < -0.5).float()
    up = (mat >= 0) & (hit.normal[:, 2] > 0.5)
    return Surface(albedo, glass, light, lamp_face, marking, up.float(), puddle_map(hit, up))


def material_of(scene: SceneTensors, hit: Hit) -> Tensor:
    """:class:`Material` id per hit ``[N]`` (-1 = sky)."""
    mat = torch.full_like(hit.obj, -1)
    valid = hit.obj >= 0
    mat[valid] = scene.material[hit.obj[valid]]
    return mat


def puddle_map(hit: Hit, mask: Tensor) -> Tensor:
    """Standing water 0..1 at the hits selected by ``mask`` (0 elsewhere)."""
    out = torch.zeros(hit.r.shape[0])
    p = hit.point[mask]
    out[mask] = smoothstep(0.42, 0.62, _value_noise(p[:, 0] / 2.5, p[:, 1] / 2.5, 4242))
    return out


def road_marking(
    x: Tensor, y: Tensor, fp_lat: Tensor, fp_long: Tensor, crosswalk_x: float
) -> Tensor:
    """Paint coverage 0..1 of the lane lines and the zebra crossing at ground points.

    ``fp_lat`` / ``fp_long``: pixel footprint across / along the viewing direction (metres).
    """
    ay = y.abs()
    dash = _coverage((torch.remainder(x, 9.0) - 1.5).abs(), 1.5, fp_long)
    centre = _coverage(ay, 0.07, fp_lat) * dash
    edge = _coverage((ay - EDGE_LINE_Y).abs(), 0.07, fp_lat)
    zebra = _coverage((torch.remainder(y + 0.25, 1.0) - 0.5).abs(), 0.25, fp_lat)
    zebra = zebra * _coverage((x - crosswalk_x - 2.0).abs(), 2.0, fp_long) * (ay < EDGE_LINE_Y)
    return torch.maximum(torch.maximum(centre, edge), zebra) * (ay < ROAD_HALF_WIDTH)


@dataclass
class _TexContext:
    scene: SceneTensors
    hit: Hit
    footprint: Tensor
    cos_inc: Tensor


@dataclass
class _TexResult:
    albedo: Tensor
    glass: Tensor
    light: Tensor
    marking: Tensor


def _result(
    albedo: Tensor,
    glass: Tensor | None = None,
    light: Tensor | None = None,
    marking: Tensor | None = None,
) -> _TexResult:
    zeros = torch.zeros(albedo.shape[0])
    return _TexResult(
        albedo,
        zeros if glass is None else glass,
        zeros if light is None else light,
        zeros if marking is None else marking,
    )


def _planar_uv(p: Tensor, nrm: Tensor) -> tuple[Tensor, Tensor]:
    """Texture coordinates on axis-aligned faces: (x, y) on top/bottom, else (along, z)."""
    horizontal = nrm[:, 2].abs() > 0.5
    x_facing = nrm[:, 0].abs() > nrm[:, 1].abs()
    along = torch.where(x_facing, p[:, 1], p[:, 0])
    u = torch.where(horizontal, p[:, 0], along)
    v = torch.where(horizontal, p[:, 1], p[:, 2])
    return u, v


def _tex_ground(ctx: _TexContext, idx: Tensor) -> _TexResult:
    p = ctx.hit.point[idx]
    fp = ctx.footprint[idx]
    albedo = torch.zeros(len(idx), 3)
    mark = torch.zeros(len(idx))
    road = p[:, 1].abs() < ROAD_HALF_WIDTH
    x, y, f = p[road, 0], p[road, 1], fp[road]
    root_cos = torch.sqrt(ctx.cos_inc[idx][road])
    asphalt = fbm(x, y, 11, f, (0.2, 0.6, 1.8, 6.0), (0.45, 0.5, 0.45, 0.4))
    patch = smoothstep(0.62, 0.68, _value_noise(x / 7.0, y / 5.0, 12))
    grey = 0.11 * (0.3 + 1.4 * asphalt) * (1 - 0.3 * patch)
    m = road_marking(x, y, f * root_cos, f / root_cos, ctx.scene.crosswalk_x)
    paint = 0.62 * (0.85 + 0.3 * _value_noise(x / 0.3, y / 0.3, 13))
    albedo[road] = torch.lerp(
        grey[:, None] * linear_rgb((1.0, 1.0, 1.03)), paint[:, None].expand(-1, 3), m[:, None]
    )
    mark[road] = m
    verge = ~road
    x, y, f = p[verge, 0], p[verge, 1], fp[verge]
    green = fbm(x, y, 14, f, (0.2, 0.7, 2.5), (0.4, 0.4, 0.5))
    albedo[verge] = (
        torch.lerp(linear_rgb((0.13, 0.10, 0.06)), linear_rgb((0.05, 0.11, 0.03)), green[:, None])
        * (0.7 + 0.6 * fbm(x, y, 15, f, (0.1,), (1.0,)))[:, None]
    )
    return _result(albedo, marking=mark)


def _tex_sidewalk(ctx: _TexContext, idx: Tensor) -> _TexResult:
    p, nrm, fp = ctx.hit.point[idx], ctx.hit.normal[idx], ctx.footprint[idx]
    base = ctx.scene.color[ctx.hit.obj[idx]]
    u, v = _planar_uv(p, nrm)
    top = nrm[:, 2] > 0.5
    tile = 0.6
    tu, tv = torch.floor(u / tile), torch.floor(v / tile)
    tone = 0.65 + 0.7 * _hash(tu, tv, 21)
    du = (u / tile - tu - 0.5).abs() * tile
    dv = (v / tile - tv - 0.5).abs() * tile
    grout = 1 - torch.maximum(
        _coverage(tile / 2 - du, 0.025, fp), _coverage(tile / 2 - dv, 0.025, fp)
    )
    tiles = tone * (0.45 + 0.55 * grout) * (0.7 + 0.6 * fbm(u, v, 22, fp, (0.15, 1.5), (0.6, 0.6)))
    kerb = 1.1 * (0.7 + 0.6 * fbm(u, v, 23, fp, (0.08, 0.5), (0.5, 0.5)))
    shade = torch.where(top, tiles, kerb)
    return _result(base * shade[:, None])


def _tex_facade(ctx: _TexContext, idx: Tensor) -> _TexResult:
    p, nrm, fp = ctx.hit.point[idx], ctx.hit.normal[idx], ctx.footprint[idx]
    obj = ctx.hit.obj[idx]
    base, prm, seed = ctx.scene.color[obj], ctx.scene.param[obj], ctx.scene.seed[obj]
    spacing, win_w, win_h, floor_h, top, offset = prm.unbind(1)
    u, z = _planar_uv(p, nrm)
    wall = 0.6 + 0.8 * fbm(u, z, seed, fp, (0.12, 0.4, 1.2, 4.0), (0.35, 0.4, 0.4, 0.4))
    band = _coverage((torch.remainder(z, floor_h) - 0.08).abs(), 0.1, fp)
    wall = wall * (1 + 0.25 * band)
    cell = torch.floor((u - offset) / spacing)
    du = (u - offset - cell * spacing - spacing / 2).abs()
    storey = torch.floor(z / floor_h)
    dz = (z - storey * floor_h - 0.9 - win_h / 2).abs()
    inside = _coverage(du, win_w / 2, fp) * _coverage(dz, win_h / 2, fp)
    frame = _coverage(du, win_w / 2 + 0.1, fp) * _coverage(dz, win_h / 2 + 0.1, fp) - inside
    allowed = ((z < top - 0.6) & (nrm[:, 2].abs() < 0.5)).float()
    inside, frame = inside * allowed, frame.clamp_min(0) * allowed
    rgb = base * wall[:, None]
    rgb = torch.lerp(rgb, linear_rgb((0.55, 0.55, 0.52)).expand_as(rgb), frame[:, None])
    glass_rgb = linear_rgb((0.03, 0.04, 0.05)) * (0.7 + 0.6 * _hash(cell, storey, seed))[:, None]
    rgb = torch.lerp(rgb, glass_rgb, inside[:, None])
    h = _hash(cell * 7 + 3, storey, seed + 99)
    lit = (h < 0.3).float() * (0.6 + 2.6 * h) * inside
    return _result(rgb, glass=inside, light=lit)


def _tex_car_body(ctx: _TexContext, idx: Tensor) -> _TexResult:
    p, nrm, fp = ctx.hit.point[idx], ctx.hit.normal[idx], ctx.footprint[idx]
    obj = ctx.hit.obj[idx]
    base, prm = ctx.scene.color[obj], ctx.scene.param[obj]
    orient, cx, cy, length, _ = prm[:, :5].unbind(1)
    x, y, z = p.unbind(1)
    rgb = base * (0.9 + 0.2 * fbm(x, z, 31, fp, (0.3,), (1.0,)))[:, None]
    low = _coverage((z - 0.12).abs(), 0.18, fp)
    rgb = torch.lerp(rgb, linear_rgb((0.03, 0.03, 0.03)).expand_as(rgb), low[:, None])
    side = nrm[:, 1].abs() > 0.5
    wheel_dx = torch.minimum((x - cx - 0.32 * length).abs(), (x - cx + 0.32 * length).abs())
    wheel = _coverage(torch.sqrt(wheel_dx**2 + (z - 0.33) ** 2), 0.32, fp) * side.float()
    rgb = torch.lerp(rgb, linear_rgb((0.02, 0.02, 0.02)).expand_as(rgb), wheel[:, None])
    end = nrm[:, 0].abs() > 0.5
    front = (nrm[:, 0] * orient > 0)[:, None]
    lamp = _coverage(((y - cy).abs() - 0.65).abs(), 0.15, fp) * _coverage(
        (z - 0.68).abs(), 0.07, fp
    )
    lamp_rgb = torch.where(front, linear_rgb((0.8, 0.75, 0.6)), linear_rgb((0.55, 0.02, 0.02)))
    rgb = torch.lerp(rgb, lamp_rgb.expand_as(rgb), (lamp * end.float())[:, None])
    plate = (
        _coverage((y - cy).abs(), 0.26, fp) * _coverage((z - 0.42).abs(), 0.06, fp) * end.float()
    )
    rgb = torch.lerp(rgb, linear_rgb((0.7, 0.7, 0.65)).expand_as(rgb), plate[:, None])
    return _result(rgb)


def _tex_car_cabin(ctx: _TexContext, idx: Tensor) -> _TexResult:
    p, nrm, fp = ctx.hit.point[idx], ctx.hit.normal[idx], ctx.footprint[idx]
    obj = ctx.hit.obj[idx]
    base, prm = ctx.scene.color[obj], ctx.scene.param[obj]
    _, cx, cy, length, width = prm[:, :5].unbind(1)
    x, y, z = p.unbind(1)
    side = nrm[:, 1].abs() > 0.5
    across = torch.where(side, (x - cx).abs() / (length / 2), (y - cy).abs() / (width / 2))
    pillar = _coverage(1.0 - across, 0.12, fp / length.clamp_min(1.0))
    roof = (nrm[:, 2] > 0.5).float()
    glass = (1 - torch.maximum(pillar, roof)) * (z < 1.38).float()
    rgb = torch.lerp(base, linear_rgb((0.02, 0.025, 0.03)).expand_as(base), glass[:, None])
    return _result(rgb, glass=glass)


def _cyl_uv(ctx: _TexContext, idx: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    p = ctx.hit.point[idx]
    prm = ctx.scene.param[ctx.hit.obj[idx]]
    theta = torch.atan2(p[:, 1] - prm[:, 1], p[:, 0] - prm[:, 0])
    return theta * prm[:, 2], p[:, 2], ctx.footprint[idx], ctx.scene.color[ctx.hit.obj[idx]]


def _tex_pole(ctx: _TexContext, idx: Tensor) -> _TexResult:
    u, z, fp, base = _cyl_uv(ctx, idx)
    rings = _coverage((torch.remainder(z, 1.0) - 0.5).abs(), 0.05, fp)
    tone = (0.85 + 0.3 * fbm(u, z, 41, fp, (0.2, 0.6), (0.5, 0.5))) * (1 - 0.35 * rings)
    return _result(base * tone[:, None])


def _tex_trunk(ctx: _TexContext, idx: Tensor) -> _TexResult:
    u, z, fp, base = _cyl_uv(ctx, idx)
    bark = 0.5 + 1.0 * fbm(u * 4.0, z, 51, fp, (0.25, 0.8), (0.6, 0.4))
    return _result(base * bark[:, None])


def _tex_canopy(ctx: _TexContext, idx: Tensor) -> _TexResult:
    p = ctx.hit.point[idx]
    nrm = ctx.hit.normal[idx]
    u, z, fp, base = _cyl_uv(ctx, idx)
    cap = nrm[:, 2].abs() > 0.5
    u = torch.where(cap, p[:, 0], u)
    z = torch.where(cap, p[:, 1], z)
    leaves = 0.3 + 1.4 * fbm(u, z, 61, fp, (0.12, 0.35, 1.0), (0.45, 0.35, 0.3))
    return _result(base * leaves[:, None].clamp_min(0.05))


def _tex_lamp(ctx: _TexContext, idx: Tensor) -> _TexResult:
    nrm = ctx.hit.normal[idx]
    base = ctx.scene.color[ctx.hit.obj[idx]]
    under = (nrm[:, 2] < -0.5)[:, None]
    return _result(torch.where(under, linear_rgb((0.7, 0.7, 0.62)).expand_as(base), base))


def _tex_sign(ctx: _TexContext, idx: Tensor) -> _TexResult:
    p, fp = ctx.hit.point[idx], ctx.footprint[idx]
    obj = ctx.hit.obj[idx]
    base, prm = ctx.scene.color[obj], ctx.scene.param[obj]
    dy, dz = (p[:, 1] - prm[:, 1]).abs(), (p[:, 2] - 2.55).abs()
    border = 1 - _coverage(dy, 0.28, fp) * _coverage(dz, 0.28, fp)
    stripe = _coverage(dz, 0.06, fp) * _coverage(dy, 0.2, fp)
    white = linear_rgb((0.7, 0.7, 0.7)).expand_as(base)
    rgb = torch.lerp(base, white, torch.maximum(border, stripe)[:, None])
    return _result(rgb)


_ALBEDO = {
    Material.GROUND: _tex_ground,
    Material.SIDEWALK: _tex_sidewalk,
    Material.FACADE: _tex_facade,
    Material.CAR_BODY: _tex_car_body,
    Material.CAR_CABIN: _tex_car_cabin,
    Material.POLE: _tex_pole,
    Material.TRUNK: _tex_trunk,
    Material.CANOPY: _tex_canopy,
    Material.LAMP_HEAD: _tex_lamp,
    Material.SIGN: _tex_sign,
}
