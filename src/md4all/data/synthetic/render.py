"""Vectorised torch ray caster and the per-condition shading of the synthetic world.

Every object is a vertical prism (an axis-aligned box or an upright capped cylinder) standing on
the ground plane z = 0, and every sensor is level. A ray is therefore described by a horizontal
line (origin ``o`` and unit direction ``d`` in the xy-plane), a start height ``z0`` and a slope
``s``: it is at ``(o + r d, z0 + s r)`` after a horizontal distance ``r``. All rays of one image
column (or one LiDAR azimuth) share their line, so the footprint intersections are computed once
per line (:func:`line_candidates`) and each ray only resolves the height interval of the few
prisms its line crosses (:func:`first_hit`). Mirror reflections off horizontal surfaces stay on
the same line (height ``2h - z0``, slope ``-s``), and sun rays are binned into parallel lines.

Shading works in linear RGB; :class:`FrameRenderer` turns one camera hit into the images of
every condition and of the two "translators" (deliberately different night / rain models).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from md4all.data.conditions import DAY_CLEAR, DAY_RAIN, NIGHT_CLEAR, NIGHT_RAIN
from md4all.data.synthetic.world import (
    CAMERA_TRANSLATION,
    EDGE_LINE_Y,
    ROAD_HALF_WIDTH,
    Material,
    SceneLayout,
    WorldConfig,
    derive_seed,
)

_EPS = 1e-3
_INF = float("inf")


# ---------------------------------------------------------------------------------------------
# Geometry and casting
# ---------------------------------------------------------------------------------------------


@dataclass
class Prisms:
    """Boxes ``[Mb,6]`` (x0, y0, z0, x1, y1, z1) and cylinders ``[Mc,5]`` (cx, cy, r, z0, z1)."""

    box: Tensor
    box_obj: Tensor
    cyl: Tensor
    cyl_obj: Tensor


@dataclass
class SceneTensors:
    """A :class:`~md4all.data.synthetic.world.SceneLayout` as float32 / int64 torch tensors."""

    box: Tensor
    box_obj: Tensor
    cyl: Tensor
    cyl_obj: Tensor
    material: Tensor
    color: Tensor
    param: Tensor
    seed: Tensor
    lamps: Tensor
    translated_lamps: Tensor
    sun: Tensor
    crosswalk_x: float
    layout_seed: int

    @classmethod
    def from_layout(cls, layout: SceneLayout) -> SceneTensors:
        f32 = torch.float32
        return cls(
            box=torch.as_tensor(layout.boxes, dtype=f32),
            box_obj=torch.as_tensor(layout.box_obj),
            cyl=torch.as_tensor(layout.cylinders, dtype=f32).reshape(-1, 5),
            cyl_obj=torch.as_tensor(layout.cyl_obj),
            material=torch.as_tensor(layout.obj_material),
            color=torch.as_tensor(layout.obj_color, dtype=f32),
            param=torch.as_tensor(layout.obj_param, dtype=f32),
            seed=torch.as_tensor(layout.obj_seed),
            lamps=torch.as_tensor(layout.lamps, dtype=f32).reshape(-1, 3),
            translated_lamps=torch.as_tensor(layout.translated_lamps, dtype=f32).reshape(-1, 3),
            sun=torch.as_tensor(layout.sun, dtype=f32),
            crosswalk_x=layout.crosswalk_x,
            layout_seed=layout.seed,
        )

    def near(self, x_lo: float, x_hi: float) -> Prisms:
        """The prisms whose x-extent overlaps ``[x_lo, x_hi]``."""
        keep_b = (self.box[:, 3] >= x_lo) & (self.box[:, 0] <= x_hi)
        cx, r = self.cyl[:, 0], self.cyl[:, 2]
        keep_c = (cx + r >= x_lo) & (cx - r <= x_hi)
        return Prisms(
            self.box[keep_b], self.box_obj[keep_b], self.cyl[keep_c], self.cyl_obj[keep_c]
        )


@dataclass
class Candidates:
    """Per line, the ``K`` prisms it crosses: footprint interval ``[r_in, r_out]`` along the line,
    the horizontal entry normal ``(nx, ny)``, the height range ``[z0, z1]`` and the object id.
    All ``[..., K]``; padding slots have ``r_in = +inf``."""

    r_in: Tensor
    r_out: Tensor
    nx: Tensor
    ny: Tensor
    z0: Tensor
    z1: Tensor
    obj: Tensor

    def index(self, idx: Tensor) -> Candidates:
        """Rows ``idx`` of line-level candidates ``[B,K]`` -> ``[len(idx),K]``."""
        return Candidates(*(getattr(self, f)[idx] for f in _CAND_FIELDS))

    def unsqueeze(self, dim: int) -> Candidates:
        return Candidates(*(getattr(self, f).unsqueeze(dim) for f in _CAND_FIELDS))


_CAND_FIELDS = ("r_in", "r_out", "nx", "ny", "z0", "z1", "obj")


def _safe_inv(x: Tensor) -> Tensor:
    return 1.0 / torch.where(x.abs() < 1e-9, torch.full_like(x, 1e-9), x)


def line_candidates(
    origin: Tensor, direction: Tensor, prisms: Prisms, min_exit: float = -_INF
) -> Candidates:
    """Intersect ``B`` horizontal lines (``origin``/``direction`` ``[B,2]``, unit directions)
    with every prism footprint and keep, per line, the prisms it crosses beyond ``min_exit``
    (0 for rays that start at the line origin; -inf keeps both directions).

    Returns :class:`Candidates` with fields ``[B,K]``, ``K`` = the most any line crosses.
    """
    o = origin[:, None, :]
    d = direction[:, None, :]
    inv = _safe_inv(direction)[:, None, :]
    box = prisms.box[None]
    tx0 = (box[..., 0] - o[..., 0]) * inv[..., 0]
    tx1 = (box[..., 3] - o[..., 0]) * inv[..., 0]
    ty0 = (box[..., 1] - o[..., 1]) * inv[..., 1]
    ty1 = (box[..., 4] - o[..., 1]) * inv[..., 1]
    txn, txf = torch.minimum(tx0, tx1), torch.maximum(tx0, tx1)
    tyn, tyf = torch.minimum(ty0, ty1), torch.maximum(ty0, ty1)
    b_in, b_out = torch.maximum(txn, tyn), torch.minimum(txf, tyf)
    x_face = txn > tyn
    zero = torch.zeros_like(b_in)
    b_nx = torch.where(x_face, -torch.sign(d[..., 0]).expand_as(b_in), zero)
    b_ny = torch.where(x_face, zero, -torch.sign(d[..., 1]).expand_as(b_in))

    cyl = prisms.cyl[None]
    oc = o - cyl[..., :2]
    half_b = (oc * d).sum(-1)
    disc = half_b**2 - ((oc**2).sum(-1) - cyl[..., 2] ** 2)
    root = torch.sqrt(disc.clamp_min(0.0))
    c_in = -half_b - root
    c_out = torch.where(disc >= 0, -half_b + root, torch.full_like(root, -_INF))
    entry = oc + c_in[..., None] * d
    c_nx = entry[..., 0] / cyl[..., 2]
    c_ny = entry[..., 1] / cyl[..., 2]

    B = origin.shape[0]
    r_in = torch.cat([b_in, c_in], 1)
    r_out = torch.cat([b_out, c_out], 1)
    valid = (r_out >= r_in) & (r_out > min_exit)
    nx, ny = torch.cat([b_nx, c_nx], 1), torch.cat([b_ny, c_ny], 1)
    z0 = torch.cat([prisms.box[:, 2], prisms.cyl[:, 3]]).expand(B, -1)
    z1 = torch.cat([prisms.box[:, 5], prisms.cyl[:, 4]]).expand(B, -1)
    obj = torch.cat([prisms.box_obj, prisms.cyl_obj]).expand(B, -1)
    k = max(1, int(valid.sum(1).max()) if valid.numel() else 0)
    key = torch.where(valid, r_in, torch.full_like(r_in, _INF))
    if key.shape[1] == 0:
        empty = torch.full((B, 1), _INF)
        zeros = torch.zeros(B, 1)
        return Candidates(empty, empty.clone(), zeros, zeros, zeros, zeros, zeros.long())
    idx = torch.topk(key, k, dim=1, largest=False, sorted=False).indices

    def take(t: Tensor) -> Tensor:
        return torch.gather(t, 1, idx)

    return Candidates(take(key), take(r_out), take(nx), take(ny), take(z0), take(z1), take(obj))


def first_hit(
    c: Candidates,
    z_start: Tensor,
    slope: Tensor,
    r_min: Tensor,
    shift: Tensor | None = None,
    ground: bool = True,
) -> tuple[Tensor, Tensor, Tensor]:
    """Nearest hit of rays ``z(r) = z_start + slope * r`` (``r > r_min``) against candidates.

    ``z_start``, ``slope``, ``r_min`` (and ``shift``, the ray origin's position along its line)
    share a shape ``S``; ``c`` broadcasts to ``S + (K,)``. Returns ``r`` ``S`` (``inf`` = miss),
    the unit normal ``S + (3,)`` and the object id ``S`` (-1 = miss, 0 = ground plane).
    """
    r_in, r_out = c.r_in, c.r_out
    if shift is not None:
        r_in = r_in - shift[..., None]
        r_out = r_out - shift[..., None]
    inv_s = _safe_inv(slope)[..., None]
    za = (c.z0 - z_start[..., None]) * inv_s
    zb = (c.z1 - z_start[..., None]) * inv_s
    zlo, zhi = torch.minimum(za, zb), torch.maximum(za, zb)
    enter = torch.maximum(torch.maximum(r_in, zlo), r_min[..., None])
    hit = enter <= torch.minimum(r_out, zhi)
    r_all = torch.where(hit, enter, torch.full_like(enter, _INF))
    r, k = r_all.min(-1)
    k = k.unsqueeze(-1)

    def pick(t: Tensor) -> Tensor:
        return torch.gather(t.expand(r_all.shape), -1, k).squeeze(-1)

    side = pick(r_in) >= pick(zlo)
    cap_nz = -torch.sign(slope)
    zero = torch.zeros_like(r)
    normal = torch.stack(
        [
            torch.where(side, pick(c.nx), zero),
            torch.where(side, pick(c.ny), zero),
            torch.where(side, zero, cap_nz),
        ],
        -1,
    )
    obj = torch.where(torch.isfinite(r), pick(c.obj), torch.full_like(k.squeeze(-1), -1))
    if ground:
        r_g = -z_start * _safe_inv(slope)
        on_ground = (slope < 0) & (r_g > r_min) & (r_g < r)
        r = torch.where(on_ground, r_g, r)
        obj = torch.where(on_ground, torch.zeros_like(obj), obj)
        up = torch.tensor([0.0, 0.0, 1.0]).expand_as(normal)
        normal = torch.where(on_ground[..., None], up, normal)
    return r, normal, obj


def occluded(prisms: Prisms, points: Tensor, toward: Tensor, bin_size: float = 0.1) -> Tensor:
    """Whether the ray from each of ``points`` ``[N,3]`` along the unit vector ``toward`` ``[3]``
    hits a prism. Rays are binned into parallel lines ``bin_size`` apart (shadow rays)."""
    horiz = toward[:2]
    norm = torch.linalg.vector_norm(horiz)
    if points.shape[0] == 0 or norm < 1e-6:
        return torch.zeros(points.shape[0], dtype=torch.bool)
    d = horiz / norm
    perp = torch.stack([-d[1], d[0]])
    lateral = torch.round(points[:, :2] @ perp / bin_size)
    bins, inverse = torch.unique(lateral, return_inverse=True)
    origins = (bins * bin_size)[:, None] * perp[None]
    cands = line_candidates(origins, d.expand(len(bins), 2), prisms).index(inverse)
    along = points[:, :2] @ d
    slope = (toward[2] / norm).expand(points.shape[0])
    r, _, _ = first_hit(
        cands, points[:, 2], slope, torch.full_like(along, _EPS), shift=along, ground=False
    )
    return torch.isfinite(r)


@dataclass
class Hit:
    """First hits of a set of rays (flattened shape ``S``).

    ``r`` horizontal distance (inf = sky), ``point`` ``S+(3,)``, ``normal`` ``S+(3,)``, ``obj``
    (-1 = sky), ``direction`` unit ray direction ``S+(3,)``, ``dist`` 3D distance.
    """

    r: Tensor
    point: Tensor
    normal: Tensor
    obj: Tensor
    direction: Tensor
    dist: Tensor


def cast_lines(
    cands: Candidates,
    origin: Tensor,
    line_dir: Tensor,
    z_start: Tensor,
    slope: Tensor,
    r_min: Tensor,
) -> Hit:
    """Resolve rays on lines: ``origin`` / ``line_dir`` broadcast to ``S+(2,)``."""
    r, normal, obj = first_hit(cands, z_start, slope, r_min)
    finite = torch.isfinite(r)
    r_safe = torch.where(finite, r, torch.zeros_like(r))
    xy = origin + r_safe[..., None] * line_dir
    point = torch.cat([xy, (z_start + slope * r_safe)[..., None]], -1)
    scale = torch.sqrt(1.0 + slope**2)
    direction = torch.cat([line_dir.expand(point[..., :2].shape), slope[..., None]], -1)
    direction = direction / scale[..., None]
    return Hit(r, point, normal, obj, direction, r * scale)


# ---------------------------------------------------------------------------------------------
# Procedural textures
# ---------------------------------------------------------------------------------------------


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


def _fbm(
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


def _rgb(values: Sequence[float]) -> Tensor:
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
    asphalt = _fbm(x, y, 11, f, (0.2, 0.6, 1.8, 6.0), (0.45, 0.5, 0.45, 0.4))
    patch = smoothstep(0.62, 0.68, _value_noise(x / 7.0, y / 5.0, 12))
    grey = 0.11 * (0.3 + 1.4 * asphalt) * (1 - 0.3 * patch)
    m = road_marking(x, y, f * root_cos, f / root_cos, ctx.scene.crosswalk_x)
    paint = 0.62 * (0.85 + 0.3 * _value_noise(x / 0.3, y / 0.3, 13))
    albedo[road] = torch.lerp(
        grey[:, None] * _rgb((1.0, 1.0, 1.03)), paint[:, None].expand(-1, 3), m[:, None]
    )
    mark[road] = m
    verge = ~road
    x, y, f = p[verge, 0], p[verge, 1], fp[verge]
    green = _fbm(x, y, 14, f, (0.2, 0.7, 2.5), (0.4, 0.4, 0.5))
    albedo[verge] = (
        torch.lerp(_rgb((0.13, 0.10, 0.06)), _rgb((0.05, 0.11, 0.03)), green[:, None])
        * (0.7 + 0.6 * _fbm(x, y, 15, f, (0.1,), (1.0,)))[:, None]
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
    tiles = tone * (0.45 + 0.55 * grout) * (0.7 + 0.6 * _fbm(u, v, 22, fp, (0.15, 1.5), (0.6, 0.6)))
    kerb = 1.1 * (0.7 + 0.6 * _fbm(u, v, 23, fp, (0.08, 0.5), (0.5, 0.5)))
    shade = torch.where(top, tiles, kerb)
    return _result(base * shade[:, None])


def _tex_facade(ctx: _TexContext, idx: Tensor) -> _TexResult:
    p, nrm, fp = ctx.hit.point[idx], ctx.hit.normal[idx], ctx.footprint[idx]
    obj = ctx.hit.obj[idx]
    base, prm, seed = ctx.scene.color[obj], ctx.scene.param[obj], ctx.scene.seed[obj]
    spacing, win_w, win_h, floor_h, top, offset = prm.unbind(1)
    u, z = _planar_uv(p, nrm)
    wall = 0.6 + 0.8 * _fbm(u, z, seed, fp, (0.12, 0.4, 1.2, 4.0), (0.35, 0.4, 0.4, 0.4))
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
    rgb = torch.lerp(rgb, _rgb((0.55, 0.55, 0.52)).expand_as(rgb), frame[:, None])
    glass_rgb = _rgb((0.03, 0.04, 0.05)) * (0.7 + 0.6 * _hash(cell, storey, seed))[:, None]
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
    rgb = base * (0.9 + 0.2 * _fbm(x, z, 31, fp, (0.3,), (1.0,)))[:, None]
    low = _coverage((z - 0.12).abs(), 0.18, fp)
    rgb = torch.lerp(rgb, _rgb((0.03, 0.03, 0.03)).expand_as(rgb), low[:, None])
    side = nrm[:, 1].abs() > 0.5
    wheel_dx = torch.minimum((x - cx - 0.32 * length).abs(), (x - cx + 0.32 * length).abs())
    wheel = _coverage(torch.sqrt(wheel_dx**2 + (z - 0.33) ** 2), 0.32, fp) * side.float()
    rgb = torch.lerp(rgb, _rgb((0.02, 0.02, 0.02)).expand_as(rgb), wheel[:, None])
    end = nrm[:, 0].abs() > 0.5
    front = (nrm[:, 0] * orient > 0)[:, None]
    lamp = _coverage(((y - cy).abs() - 0.65).abs(), 0.15, fp) * _coverage(
        (z - 0.68).abs(), 0.07, fp
    )
    lamp_rgb = torch.where(front, _rgb((0.8, 0.75, 0.6)), _rgb((0.55, 0.02, 0.02)))
    rgb = torch.lerp(rgb, lamp_rgb.expand_as(rgb), (lamp * end.float())[:, None])
    plate = (
        _coverage((y - cy).abs(), 0.26, fp) * _coverage((z - 0.42).abs(), 0.06, fp) * end.float()
    )
    rgb = torch.lerp(rgb, _rgb((0.7, 0.7, 0.65)).expand_as(rgb), plate[:, None])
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
    rgb = torch.lerp(base, _rgb((0.02, 0.025, 0.03)).expand_as(base), glass[:, None])
    return _result(rgb, glass=glass)


def _cyl_uv(ctx: _TexContext, idx: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    p = ctx.hit.point[idx]
    prm = ctx.scene.param[ctx.hit.obj[idx]]
    theta = torch.atan2(p[:, 1] - prm[:, 1], p[:, 0] - prm[:, 0])
    return theta * prm[:, 2], p[:, 2], ctx.footprint[idx], ctx.scene.color[ctx.hit.obj[idx]]


def _tex_pole(ctx: _TexContext, idx: Tensor) -> _TexResult:
    u, z, fp, base = _cyl_uv(ctx, idx)
    rings = _coverage((torch.remainder(z, 1.0) - 0.5).abs(), 0.05, fp)
    tone = (0.85 + 0.3 * _fbm(u, z, 41, fp, (0.2, 0.6), (0.5, 0.5))) * (1 - 0.35 * rings)
    return _result(base * tone[:, None])


def _tex_trunk(ctx: _TexContext, idx: Tensor) -> _TexResult:
    u, z, fp, base = _cyl_uv(ctx, idx)
    bark = 0.5 + 1.0 * _fbm(u * 4.0, z, 51, fp, (0.25, 0.8), (0.6, 0.4))
    return _result(base * bark[:, None])


def _tex_canopy(ctx: _TexContext, idx: Tensor) -> _TexResult:
    p = ctx.hit.point[idx]
    nrm = ctx.hit.normal[idx]
    u, z, fp, base = _cyl_uv(ctx, idx)
    cap = nrm[:, 2].abs() > 0.5
    u = torch.where(cap, p[:, 0], u)
    z = torch.where(cap, p[:, 1], z)
    leaves = 0.3 + 1.4 * _fbm(u, z, 61, fp, (0.12, 0.35, 1.0), (0.45, 0.35, 0.3))
    return _result(base * leaves[:, None].clamp_min(0.05))


def _tex_lamp(ctx: _TexContext, idx: Tensor) -> _TexResult:
    nrm = ctx.hit.normal[idx]
    base = ctx.scene.color[ctx.hit.obj[idx]]
    under = (nrm[:, 2] < -0.5)[:, None]
    return _result(torch.where(under, _rgb((0.7, 0.7, 0.62)).expand_as(base), base))


def _tex_sign(ctx: _TexContext, idx: Tensor) -> _TexResult:
    p, fp = ctx.hit.point[idx], ctx.footprint[idx]
    obj = ctx.hit.obj[idx]
    base, prm = ctx.scene.color[obj], ctx.scene.param[obj]
    dy, dz = (p[:, 1] - prm[:, 1]).abs(), (p[:, 2] - 2.55).abs()
    border = 1 - _coverage(dy, 0.28, fp) * _coverage(dz, 0.28, fp)
    stripe = _coverage(dz, 0.06, fp) * _coverage(dy, 0.2, fp)
    white = _rgb((0.7, 0.7, 0.7)).expand_as(base)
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


# ---------------------------------------------------------------------------------------------
# Lighting models
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NightModel:
    """A night light-transport model. The real one and the translator's differ in lamp
    placement, headlight cones, emissive windows, noise and gamma (ARCHITECTURE §5)."""

    ambient: float
    ambient_tint: tuple[float, float, float]
    ambient_up: float  # share of the ambient that depends on the normal's z
    headlights: tuple[tuple[float, float, float], ...]  # positions in the ego frame
    headlight_pitch_deg: float
    cone_inner_deg: float
    cone_outer_deg: float
    headlight_intensity: float
    beam_spread: float  # radians below the horizontal over which the beam fades by 1/e
    headlight_color: tuple[float, float, float]
    low_beam_cutoff: bool
    translated_lamps: bool  # light from the translator's own lamp positions, not the poles
    lamp_intensity: float
    lamp_color: tuple[float, float, float]
    lamp_downward: float  # exponent of the downward emission lobe (0 = isotropic)
    windows: bool
    lamp_heads: bool
    glow_sprites: bool
    glare: tuple[float, float, float, float]  # (gain, sigma px, gain, sigma px) of the bloom
    gamma: float
    shot_noise: float  # variance per unit linear signal
    read_noise: float  # std in linear units
    post_noise: float  # std after gamma
    blur: float  # px
    tint: tuple[float, float, float]
    exposure: float


REAL_NIGHT = NightModel(
    ambient=0.025,
    ambient_tint=(0.6, 0.7, 1.0),
    ambient_up=0.5,
    headlights=((3.7, 0.75, 0.7), (3.7, -0.75, 0.7)),
    headlight_pitch_deg=-3.0,
    cone_inner_deg=12.0,
    cone_outer_deg=24.0,
    headlight_intensity=900.0,
    beam_spread=0.06,
    headlight_color=(1.0, 0.96, 0.88),
    low_beam_cutoff=True,
    translated_lamps=False,
    lamp_intensity=55.0,
    lamp_color=(1.0, 0.72, 0.42),
    lamp_downward=1.0,
    windows=True,
    lamp_heads=True,
    glow_sprites=False,
    glare=(0.35, 2.0, 0.12, 7.0),
    gamma=2.2,
    shot_noise=0.002,
    read_noise=0.003,
    post_noise=0.0,
    blur=0.0,
    tint=(1.0, 1.0, 1.0),
    exposure=0.3,
)

TRANSLATED_NIGHT = NightModel(
    ambient=0.025,
    ambient_tint=(0.75, 0.75, 0.85),
    ambient_up=0.0,
    headlights=((3.7, 0.0, 0.6),),
    headlight_pitch_deg=-1.0,
    cone_inner_deg=18.0,
    cone_outer_deg=34.0,
    headlight_intensity=420.0,
    beam_spread=0.09,
    headlight_color=(1.0, 1.0, 0.95),
    low_beam_cutoff=False,
    translated_lamps=True,
    lamp_intensity=16.0,
    lamp_color=(1.0, 0.84, 0.62),
    lamp_downward=0.5,
    windows=False,
    lamp_heads=False,
    glow_sprites=True,
    glare=(0.0, 1.0, 0.0, 1.0),
    gamma=2.0,
    shot_noise=0.0,
    read_noise=0.0,
    post_noise=0.025,
    blur=0.6,
    tint=(0.95, 0.98, 1.05),
    exposure=0.24,
)


@dataclass(frozen=True)
class RainModel:
    """A rain model: overcast light, wet surfaces and reflections, haze and lens effects."""

    ambient: float
    ambient_tint: tuple[float, float, float]
    ambient_up: float
    wet_darkening: float
    reflection: str  # "puddles": Fresnel x puddle map, sharp; "glossy": uniform, blurred
    haze_distance: float
    haze_color: tuple[float, float, float]
    blur: float
    droplets: str  # "lens": persistent refracting drops; "smear": per-frame blurry blobs
    streaks: int


REAL_RAIN = RainModel(
    ambient=1.15,
    ambient_tint=(0.85, 0.88, 0.93),
    ambient_up=0.45,
    wet_darkening=0.55,
    reflection="puddles",
    haze_distance=110.0,
    haze_color=(0.50, 0.52, 0.55),
    blur=0.7,
    droplets="lens",
    streaks=45,
)
TRANSLATED_RAIN = RainModel(
    ambient=1.0,
    ambient_tint=(0.80, 0.85, 0.95),
    ambient_up=0.3,
    wet_darkening=0.7,
    reflection="glossy",
    haze_distance=90.0,
    haze_color=(0.55, 0.58, 0.63),
    blur=0.85,
    droplets="smear",
    streaks=0,
)

_SUN = (2.1, 1.0, 0.95, 0.86)  # irradiance, colour
_SKY_AMBIENT = (0.42, 0.62, 0.72, 0.95)


def sky_radiance(direction: Tensor, kind: str, sun: Tensor) -> Tensor:
    """Sky colour ``[N,3]`` (linear) for unit view directions ``[N,3]``; kind day/overcast/night."""
    dz = direction[:, 2].clamp(-1.0, 1.0)
    elev = torch.asin(dz).clamp_min(0.0)
    az = torch.atan2(direction[:, 1], direction[:, 0])
    zeros = torch.zeros_like(az)
    clouds = _fbm(az * 6.0, elev * 14.0, 71, zeros, (1.0, 0.4, 0.15), (0.5, 0.3, 0.2))
    t = (elev / 0.7).clamp(0.0, 1.0).sqrt()[:, None]
    if kind == "day":
        rgb = torch.lerp(_rgb((0.62, 0.72, 0.86)), _rgb((0.16, 0.32, 0.70)), t)
        rgb = torch.lerp(
            rgb, _rgb((0.85, 0.85, 0.86)), 0.85 * smoothstep(0.5, 0.72, clouds)[:, None]
        )
        glow = ((direction @ sun).clamp_min(0.0) ** 48)[:, None]
        return rgb + glow * _rgb((1.0, 0.9, 0.7)) * 0.5
    if kind == "overcast":
        return _rgb((0.50, 0.52, 0.55)) * (0.8 + 0.35 * clouds + 0.15 * t.squeeze(1))[:, None]
    glow = torch.exp(-elev / 0.12)[:, None] * _rgb((0.022, 0.016, 0.011))
    return _rgb((0.003, 0.004, 0.008)) * (0.6 + 0.8 * clouds)[:, None] + glow


def _ego_to_scene(points: Tensor, ego: tuple[float, float, float]) -> Tensor:
    x, y, yaw = ego
    c, s = math.cos(yaw), math.sin(yaw)
    rot = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return points @ rot.T + torch.tensor([x, y, 0.0])


def _glass_sky(hit: Hit, surf: Surface, kind: str, sun: Tensor, gain: float) -> Tensor:
    """The sky mirrored by window glass, ``[N,3]`` (zero off the glass)."""
    out = torch.zeros(hit.r.shape[0], 3)
    idx = torch.nonzero(surf.glass > 0).squeeze(1)
    d, n = hit.direction[idx], hit.normal[idx]
    refl = d - 2 * (d * n).sum(-1, keepdim=True) * n
    out[idx] = sky_radiance(refl, kind, sun) * (gain * surf.glass[idx])[:, None]
    return out


def shade_day(scene: SceneTensors, hit: Hit, surf: Surface, prisms: Prisms) -> Tensor:
    """Sun with shadows plus sky ambient; window glass mirrors the sky. Returns ``[N,3]``."""
    rad = torch.zeros_like(surf.albedo)
    solid = hit.obj >= 0
    sun = scene.sun
    irr, *sun_col = _SUN
    amb, *amb_col = _SKY_AMBIENT
    n = hit.normal[solid]
    cos_sun = (n @ sun).clamp_min(0.0)
    lit = torch.nonzero(cos_sun > 0).squeeze(1)
    vis = torch.zeros_like(cos_sun)
    pts = hit.point[solid][lit] + n[lit] * 0.05
    vis[lit] = (~occluded(prisms, pts, sun)).float()
    sky = amb * (0.55 + 0.45 * n[:, 2])[:, None] * _rgb(amb_col)
    e = irr * (cos_sun * vis)[:, None] * _rgb(sun_col) + sky
    rad[solid] = surf.albedo[solid] * e
    rad += _glass_sky(hit, surf, "day", sun, 0.35)
    rad[~solid] = sky_radiance(hit.direction[~solid], "day", sun)
    return rad


def shade_overcast(scene: SceneTensors, hit: Hit, surf: Surface, model: RainModel) -> Tensor:
    """Diffuse overcast light on wet surfaces (no reflections). Returns ``[N,3]``."""
    rad = torch.zeros_like(surf.albedo)
    solid = hit.obj >= 0
    n = hit.normal[solid]
    e = model.ambient * (1 - model.ambient_up + model.ambient_up * n[:, 2])[:, None]
    wet = 1 - (1 - model.wet_darkening) * surf.wet[solid]
    rad[solid] = surf.albedo[solid] * wet[:, None] * e * _rgb(model.ambient_tint)
    rad += _glass_sky(hit, surf, "overcast", scene.sun, 0.3)
    rad[~solid] = sky_radiance(hit.direction[~solid], "overcast", scene.sun)
    return rad


def shade_night(
    scene: SceneTensors,
    hit: Hit,
    surf: Surface,
    model: NightModel,
    ego: tuple[float, float, float],
    wet: bool,
) -> Tensor:
    """Ambient + headlight cones + street lamps (cos/d² falloff) + emission. ``[N,3]``."""
    rad = torch.zeros_like(surf.albedo)
    solid = hit.obj >= 0
    p, n = hit.point[solid], hit.normal[solid]
    e = (
        model.ambient
        * (1 - model.ambient_up + model.ambient_up * n[:, 2])[:, None]
        * _rgb(model.ambient_tint)
    )
    yaw = ego[2]
    pitch = math.radians(model.headlight_pitch_deg)
    axis = torch.tensor(
        [math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)]
    )
    cos_in, cos_out = (
        math.cos(math.radians(model.cone_inner_deg)),
        math.cos(math.radians(model.cone_outer_deg)),
    )
    heads = _ego_to_scene(torch.tensor(model.headlights), ego)
    for h in heads:
        to_light = h - p
        d2 = (to_light**2).sum(-1).clamp_min(0.25)
        lvec = to_light / d2.sqrt()[:, None]
        spot = smoothstep(cos_out, cos_in, -(lvec @ axis))
        # Beams are aimed far: intensity falls off with the angle below the horizontal.
        spot = spot * torch.exp(-lvec[:, 2].clamp_min(0.0) / model.beam_spread)
        if model.low_beam_cutoff:
            spot = spot * smoothstep(0.03, -0.01, -lvec[:, 2])
        irr = model.headlight_intensity * spot * (n * lvec).sum(-1).clamp_min(0.0) / d2
        e = e + irr[:, None] * _rgb(model.headlight_color)
    lamps = scene.translated_lamps if model.translated_lamps else scene.lamps
    lamps = lamps[(lamps[:, 0] - ego[0]).abs() < 90.0]
    specular = torch.zeros(p.shape[0])
    if lamps.shape[0]:
        to_light = lamps[None] - p[:, None]
        d2 = (to_light**2).sum(-1).clamp_min(0.25)
        lvec = to_light / d2.sqrt()[..., None]
        lobe = lvec[..., 2].clamp_min(0.0) ** model.lamp_downward if model.lamp_downward else 1.0
        irr = (
            model.lamp_intensity
            * (0.08 + 0.92 * lobe)
            * (n[:, None] * lvec).sum(-1).clamp_min(0.0)
            / d2
        )
        e = e + irr.sum(1)[:, None] * _rgb(model.lamp_color)
        if wet:
            half = lvec - hit.direction[solid][:, None]
            half = half / torch.linalg.vector_norm(half, dim=-1, keepdim=True).clamp_min(1e-6)
            spec = (n[:, None] * half).sum(-1).clamp_min(0.0) ** 60
            specular = (
                (model.lamp_intensity * 1.5 * spec / d2).sum(1)
                * surf.wet[solid]
                * (0.3 + 0.7 * surf.puddle[solid])
            )
    emission = torch.zeros_like(e)
    if model.windows:
        emission = emission + surf.window_light[solid][:, None] * _rgb((1.0, 0.78, 0.5)) * 0.5
    if model.lamp_heads:
        emission = emission + surf.lamp_face[solid][:, None] * _rgb(model.lamp_color) * 14.0
    wet_scale = (1 - 0.45 * surf.wet[solid])[:, None] if wet else 1.0
    rad[solid] = (
        surf.albedo[solid] * wet_scale * e + emission + specular[:, None] * _rgb(model.lamp_color)
    )
    rad[~solid] = sky_radiance(hit.direction[~solid], "night", scene.sun)
    return rad


# ---------------------------------------------------------------------------------------------
# Image-space effects (images are [3,H,W] float tensors)
# ---------------------------------------------------------------------------------------------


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


def _to_uint8(img: Tensor, gamma: float) -> np.ndarray:
    """Linear ``[3,H,W]`` -> ``[H,W,3]`` uint8 after gamma."""
    out = img.clamp(0.0, 1.0) ** (1.0 / gamma)
    return (out * 255.0 + 0.5).to(torch.uint8).permute(1, 2, 0).contiguous().numpy()


def _lens_droplets(img: Tensor, drops: Tensor, frame: int) -> Tensor:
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


def _smear_droplets(img: Tensor, gen: torch.Generator) -> Tensor:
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


def _streaks(img: Tensor, gen: torch.Generator, count: int, level: float) -> Tensor:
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


def _bloom(img: Tensor, glare: tuple[float, float, float, float], threshold: float = 0.9) -> Tensor:
    g1, s1, g2, s2 = glare
    if g1 == 0 and g2 == 0:
        return img
    bright = (img - threshold).clamp_min(0.0)
    return img + g1 * blur(bright, s1) + g2 * blur(bright, s2)


# Public names of the image-space effects, for the image-space translators
# (md4all.translation.image); all take and return [3,H,W] float tensors on the CPU.
smear_droplets = _smear_droplets
rain_streaks = _streaks
bloom = _bloom


# ---------------------------------------------------------------------------------------------
# Frames
# ---------------------------------------------------------------------------------------------


@dataclass
class View:
    """The primary hits of one camera frame (flattened ``[H*W]``, row-major) and what the
    reflection rays reuse: per-column candidates ``[1,W,K]``, the column lines, slopes ``[H,W]``.
    ``depth`` ``[H,W]`` is camera z in metres (0 = sky)."""

    hit: Hit
    surface: Surface
    depth: Tensor
    cands: Candidates
    origin: Tensor
    line_dir: Tensor
    slope: Tensor
    prisms: Prisms
    ego: tuple[float, float, float]
    frame: int


class FrameRenderer:
    """Renders the camera images of one scene: :meth:`view` casts, :meth:`render` shades one of
    the four conditions, :meth:`translate` runs the translator's night / rain models."""

    def __init__(self, scene: SceneTensors, config: WorldConfig) -> None:
        self.scene = scene
        self.width, self.height = config.width, config.height
        self.fx = config.fx
        k = config.intrinsics
        self._centre = (float(k[0, 2]), float(k[1, 2]))
        xn = (torch.arange(config.width, dtype=torch.float64) - k[0, 2]) / k[0, 0]
        yn = (torch.arange(config.height, dtype=torch.float64) - k[1, 2]) / k[1, 1]
        norm = torch.sqrt(1.0 + xn**2)
        self._col_ego = torch.stack([1.0 / norm, -xn / norm], 1).float()  # [W,2]
        self._slope = (-yn[:, None] / norm[None, :]).float()  # [H,W]
        self._depth_scale = (1.0 / norm).float()  # horizontal distance -> camera z
        gen = self._generator(-1, "droplets")
        count = int(torch.randint(8, 15, (1,), generator=gen))
        drops = torch.rand(count, 4, generator=gen)
        drops[:, 2] = 1.8 + drops[:, 2] * 0.035 * config.width
        drops[:, 3] = 0.1 + 0.4 * drops[:, 3]
        self._drops = drops

    def _generator(self, frame: int, stream: str) -> torch.Generator:
        return torch.Generator().manual_seed(derive_seed(self.scene.layout_seed, frame, stream))

    def view(self, ego: tuple[float, float, float], frame: int) -> View:
        """Cast the camera rays of the ego pose ``(x, y, yaw)`` (scene frame)."""
        x, y, yaw = ego
        c, s = math.cos(yaw), math.sin(yaw)
        tx, ty, tz = CAMERA_TRANSLATION
        origin = torch.tensor([x + c * tx - s * ty, y + s * tx + c * ty])
        line_dir = self._col_ego @ torch.tensor([[c, -s], [s, c]]).T
        prisms = self.scene.near(float(origin[0]) - 3.0, float(origin[0]) + 250.0)
        cands = line_candidates(origin.expand(self.width, 2), line_dir, prisms, 0.0)
        cands = cands.unsqueeze(0)
        z = torch.full((self.height, self.width), tz)
        hit = cast_lines(cands, origin, line_dir[None], z, self._slope, torch.zeros_like(z))
        depth = torch.where(torch.isfinite(hit.r), hit.r * self._depth_scale[None], 0.0)
        flat = flatten_hit(hit)
        return View(
            flat,
            surface_at(self.scene, flat, self.fx),
            depth,
            cands,
            origin,
            line_dir[None],
            self._slope,
            prisms,
            ego,
            frame,
        )

    def render(self, view: View, condition: str) -> np.ndarray:
        """The real render of ``condition`` as ``[H,W,3]`` uint8."""
        if condition == DAY_CLEAR:
            rad = shade_day(self.scene, view.hit, view.surface, view.prisms)
            return _to_uint8(self._image(rad), 2.2)
        if condition == NIGHT_CLEAR:
            return self._night(view, REAL_NIGHT)
        if condition == DAY_RAIN:
            return self._rain(view, REAL_RAIN, None)
        if condition == NIGHT_RAIN:
            return self._rain(view, REAL_RAIN, REAL_NIGHT)
        raise ValueError(f"unknown condition {condition!r}")

    def translate(self, view: View, target: str) -> np.ndarray:
        """The translator's image of ``target`` (``night`` or ``rain``) as ``[H,W,3]`` uint8."""
        if target == "night":
            return self._night(view, TRANSLATED_NIGHT)
        if target == "rain":
            return self._rain(view, TRANSLATED_RAIN, None)
        raise ValueError(f"unknown translation target {target!r}; expected 'night' or 'rain'")

    def _image(self, rad: Tensor) -> Tensor:
        return rad.T.reshape(3, self.height, self.width)

    def _night(self, view: View, model: NightModel) -> np.ndarray:
        rad = shade_night(self.scene, view.hit, view.surface, model, view.ego, wet=False)
        img = self._image(rad)
        if model.glow_sprites:
            img = img + self._glows(view, model)
        return self._night_sensor(_bloom(img, model.glare), model, view.frame)

    def _night_sensor(self, img: Tensor, model: NightModel, frame: int) -> np.ndarray:
        gen = self._generator(frame, "sensor")
        img = blur(img, model.blur) * (model.exposure * _rgb(model.tint))[:, None, None]
        if model.shot_noise or model.read_noise:
            std = torch.sqrt(img.clamp_min(0.0) * model.shot_noise + model.read_noise**2)
            img = img + std * torch.randn(img.shape, generator=gen)
        out = img.clamp(0.0, 1.0) ** (1.0 / model.gamma)
        if model.post_noise:
            out = out + model.post_noise * torch.randn(out.shape, generator=gen)
        return _to_uint8(out.clamp(0.0, 1.0), 1.0)

    def _rain(self, view: View, model: RainModel, night: NightModel | None) -> np.ndarray:
        hit, surf = view.hit, view.surface
        wet, refl_hit = self._reflected(view)
        if night is None:
            diffuse = shade_overcast(self.scene, hit, surf, model)
        else:
            diffuse = shade_night(self.scene, hit, surf, night, view.ego, wet=True)
        cos = (hit.normal * hit.direction).sum(-1).abs()
        if model.reflection == "puddles":  # ray-traced mirror, Fresnel x puddle map
            refl_surf = surface_at(self.scene, refl_hit, self.fx)
            mirror = torch.zeros_like(surf.albedo)
            if night is None:
                mirror[wet] = shade_overcast(self.scene, refl_hit, refl_surf, model)
            else:
                mirror[wet] = shade_night(self.scene, refl_hit, refl_surf, night, view.ego, False)
            fresnel = 0.04 + 0.96 * (1 - cos) ** 5
            amount = fresnel * (0.35 + 0.65 * surf.puddle) * (1 - 0.6 * surf.marking)
        else:  # screen-space glossy reflection: what the camera itself sees, blurred
            mirror = self._screen_space(view, wet, refl_hit, self._image(diffuse), model)
            mirror = blur(self._image(mirror), 0.5, 2.0).reshape(3, -1).T
            amount = 0.3 * (1 - cos) ** 2
        amount = (amount * surf.wet).clamp(0.0, 0.85)[:, None]
        rad = (1 - amount) * diffuse + amount * mirror
        haze = _rgb(model.haze_color) * (0.025 if night is not None else 1.0)
        fog = 1 - torch.exp(-hit.dist / model.haze_distance)
        fog = torch.where(hit.obj >= 0, fog, torch.zeros_like(fog))[:, None]
        img = self._image(torch.lerp(rad, haze.expand_as(rad), fog))
        if night is not None:
            glare = night.glare
            img = _bloom(img, (glare[0] * 1.6, glare[1] * 1.3, glare[2] * 1.8, glare[3]))
        img = blur(img, model.blur)
        gen = self._generator(view.frame, "rain")
        if model.droplets == "lens":
            img = _lens_droplets(img, self._drops, view.frame)
        else:
            img = _smear_droplets(img, gen)
        img = _streaks(img, gen, model.streaks, 0.75 if night is None else 0.075)
        if night is not None:
            return self._night_sensor(img, night, view.frame)
        return _to_uint8(img, 2.2)

    def _reflected(self, view: View) -> tuple[Tensor, Hit]:
        """Mirror rays off the up-facing (wet) pixels: the same column lines at height
        ``2h - z`` with slope ``-s``. Returns the pixel indices ``[n]`` and their hits."""
        wet = torch.nonzero(view.surface.wet > 0).squeeze(1)
        column = wet % self.width
        cands = Candidates(*(getattr(view.cands, f)[0, column] for f in _CAND_FIELDS))
        z_start = 2 * view.hit.point[wet, 2] - CAMERA_TRANSLATION[2]
        slope = -view.slope.reshape(-1)[wet]
        hit = cast_lines(
            cands, view.origin, view.line_dir[0, column], z_start, slope, view.hit.r[wet] + _EPS
        )
        return wet, hit

    def _screen_space(
        self, view: View, wet: Tensor, refl: Hit, image: Tensor, model: RainModel
    ) -> Tensor:
        """Reflection colours ``[H*W,3]`` looked up in ``image`` ``[3,H,W]``: a reflected hit
        lies in its pixel's column, so only its row is needed; hits the camera does not see
        (occluded, off-screen, sky) take the overcast sky colour."""
        h, w = self.height, self.width
        out = torch.zeros(h * w, 3)
        column = wet % w
        z_cam = CAMERA_TRANSLATION[2]
        depth = refl.r * self._depth_scale[column]
        finite = torch.isfinite(depth)
        depth = torch.where(finite, depth, torch.ones_like(depth))
        row = self._centre[1] + self.fx * (z_cam - refl.point[:, 2]) / depth
        rows = row.round().long().clamp(0, h - 1)
        seen = view.depth[rows, column]
        visible = finite & (row > -0.5) & (row < h - 0.5) & ((seen - depth).abs() < 0.05 * depth)
        hidden = ~visible
        sky = sky_radiance(refl.direction[hidden], "overcast", self.scene.sun)
        out[wet[hidden]] = sky * _rgb(model.ambient_tint)
        out[wet[visible]] = image.reshape(3, -1).T[rows[visible] * w + column[visible]]
        return out

    def _glows(self, view: View, model: NightModel) -> Tensor:
        """Glow sprites at the translator's lamp positions that are in view and unoccluded."""
        h, w = self.height, self.width
        c, s = math.cos(view.ego[2]), math.sin(view.ego[2])
        rel = self.scene.translated_lamps - torch.tensor(
            [float(view.origin[0]), float(view.origin[1]), CAMERA_TRANSLATION[2]]
        )
        z_cam = rel[:, 0] * c + rel[:, 1] * s
        x_cam = rel[:, 0] * s - rel[:, 1] * c
        y_cam = -rel[:, 2]
        front = z_cam > 1.0
        u = self.fx * x_cam / z_cam.clamp_min(1e-3) + self._centre[0]
        v = self.fx * y_cam / z_cam.clamp_min(1e-3) + self._centre[1]
        inside = front & (u > -4) & (u < w + 3) & (v > -4) & (v < h + 3)
        out = torch.zeros(3, h, w)
        if not bool(inside.any()):
            return out
        u, v, z_cam = u[inside], v[inside], z_cam[inside]
        ui = u.round().long().clamp(0, w - 1)
        vi = v.round().long().clamp(0, h - 1)
        d = view.depth[vi, ui]
        visible = (d == 0) | (d > z_cam - 0.5)
        u, v, z_cam = u[visible], v[visible], z_cam[visible]
        sigma = (1.0 + 25.0 / z_cam).clamp(1.0, 6.0)
        vv, uu = torch.meshgrid(
            torch.arange(h, dtype=torch.float32),
            torch.arange(w, dtype=torch.float32),
            indexing="ij",
        )
        q = ((uu[None] - u[:, None, None]) ** 2 + (vv[None] - v[:, None, None]) ** 2) / (
            2 * sigma[:, None, None] ** 2
        )
        blob = torch.exp(-q).sum(0) * 1.2
        return blob[None] * _rgb(model.lamp_color)[:, None, None]


def flatten_hit(hit: Hit) -> Hit:
    """The same hits with the leading dimensions flattened to ``[N]``."""
    return Hit(
        hit.r.reshape(-1),
        hit.point.reshape(-1, 3),
        hit.normal.reshape(-1, 3),
        hit.obj.reshape(-1),
        hit.direction.reshape(-1, 3),
        hit.dist.reshape(-1),
    )
