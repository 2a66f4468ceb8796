"""Static scene geometry of the emulated world and a vectorised ray caster.

The lidar emulator asks ``WorldView.raycast`` for ranges along hundreds of rays at
a time (one VLP-16 packet is 384 rays, DESIGN.md section 5), so every primitive is
intersected with all rays at once as (rays x primitives) numpy arrays. Primitives:

- the ground plane ``z = 0``;
- walls: vertical rectangles standing on a 2D segment, from ``z = 0`` to a height;
- axis-aligned boxes (slab method);
- vertical cylinders with flat caps.

Speed (benchmarks/drivers.py, "VLP-16 emulator" rows): before the exact tests, each
primitive's bounding circle in the ground plane is checked against every ray's 2D
line (a few multiplies per ray and primitive); primitives that no ray of the batch can
reach within ``max_range`` are left out, so a packet's narrow azimuth sector is cast
against the one or two primitives it can see. The cull is conservative (the circles
enclose the primitives, with a margin), so distances are the same as without it.

What it does not model: surface reflectivity, beam divergence, multiple returns and
moving objects (targets and robots are not seen by the lidar).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

_EPS = 1e-12
_CULL_MARGIN_M = 1e-6


@dataclass(frozen=True)
class Scene:
    """Arrays of primitives, one row each.

    ``walls``: (W, 5) rows ``x0, y0, x1, y1, height``; ``boxes``: (B, 6) rows
    ``xmin, ymin, zmin, xmax, ymax, zmax``; ``cylinders``: (C, 5) rows
    ``cx, cy, radius, zmin, zmax``.
    """

    walls: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    cylinders: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    ground: bool = True

    def __post_init__(self) -> None:
        for name, width in (("walls", 5), ("boxes", 6), ("cylinders", 5)):
            array = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1, width)
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        w, b, c = self.walls, self.boxes, self.cylinders
        centers = np.concatenate(
            [(w[:, 0:2] + w[:, 2:4]) / 2, (b[:, 0:2] + b[:, 3:5]) / 2, c[:, 0:2]]
        )
        radii = np.concatenate([
            np.hypot(*(w[:, 2:4] - w[:, 0:2]).T) / 2, np.hypot(*(b[:, 3:5] - b[:, 0:2]).T) / 2,
            c[:, 2]]) + _CULL_MARGIN_M  # fmt: skip
        object.__setattr__(self, "_centers", centers)
        object.__setattr__(self, "_radii", radii)

    def _reachable(self, o: np.ndarray, d: np.ndarray, max_range: float) -> np.ndarray:
        """Per primitive (walls, boxes, cylinders in order): can any ray reach its circle?"""
        centers, radii = self._centers, self._radii  # type: ignore[attr-defined]
        if len(o) and np.all(o == o[0]):
            return _reachable_from(o[0], d, max_range, centers, radii)
        dx, dy = d[:, 0:1], d[:, 1:2]
        rx, ry = centers[None, :, 0] - o[:, 0:1], centers[None, :, 1] - o[:, 1:2]
        norm = np.sqrt(dx * dx + dy * dy)  # |d_xy|: 2D distance per unit of ray parameter
        along = rx * dx + ry * dy  # = |d_xy| x (projection of the centre on the 2D ray)
        cross = np.abs(rx * dy - ry * dx)  # = |d_xy| x (distance of the centre to the line)
        reach = radii[None, :] * norm
        ok = (cross <= reach) & (along >= -reach) & (along <= (max_range * norm + radii) * norm)
        return ok.any(axis=0)

    def raycast(self, origins: np.ndarray, directions: np.ndarray, max_range: float) -> np.ndarray:
        """Nearest hit distance along each unit direction, ``nan`` beyond ``max_range``."""
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        if o.shape != d.shape:
            raise ValueError(f"origins {o.shape} and directions {d.shape} must match")
        best = np.full(len(o), np.inf)
        if self.ground:
            np.minimum(best, _ground(o, d), out=best)
        keep = self._reachable(o, d, max_range)
        nw, nb = len(self.walls), len(self.boxes)
        walls, boxes = self.walls[keep[:nw]], self.boxes[keep[nw : nw + nb]]
        cylinders = self.cylinders[keep[nw + nb :]]
        if len(walls):
            np.minimum(best, _walls(o, d, walls).min(axis=1), out=best)
        if len(boxes):
            np.minimum(best, _boxes(o, d, boxes).min(axis=1), out=best)
        if len(cylinders):
            np.minimum(best, _cylinders(o, d, cylinders).min(axis=1), out=best)
        best[best > max_range] = np.nan
        return best


def _reachable_from(
    origin: np.ndarray, d: np.ndarray, max_range: float, centers: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """``Scene._reachable`` for rays sharing one origin (a lidar batch): a ray can reach
    a circle of radius r at distance D if the angle between its 2D direction and the
    centre is at most asin(r / D), i.e. ``cos >= sqrt(1 - (r / D)^2)``."""
    rel = centers - origin[:2]
    dist = np.hypot(rel[:, 0], rel[:, 1])
    inside = dist <= radii
    with np.errstate(divide="ignore", invalid="ignore"):
        unit_c = rel / dist[:, None]
        limit = np.sqrt(np.maximum(0.0, 1.0 - (radii / dist) ** 2)) - 1e-9
    norm = np.hypot(d[:, 0], d[:, 1])
    if np.any(norm < 1e-9):  # a (near) vertical ray: keep everything, conservatively
        return dist - radii <= max_range
    cos = (d[:, :2] / norm[:, None]) @ np.where(inside[:, None], 0.0, unit_c).T
    seen = inside | (cos >= np.where(inside, -np.inf, limit)).any(axis=0)
    return seen & (dist - radii <= max_range)


def _positive(t: np.ndarray) -> np.ndarray:
    """Keep hits in front of the origin; everything else becomes +inf."""
    return np.where(np.isfinite(t) & (t > _EPS), t, np.inf)


def _ground(o: np.ndarray, d: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d[:, 2] < -_EPS, -o[:, 2] / d[:, 2], np.inf)
    return _positive(t)


def _walls(o: np.ndarray, d: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Ray (xy projection) against segments; the 3D ray parameter equals the 2D one."""
    p0 = walls[None, :, 0:2]
    e = walls[None, :, 2:4] - p0  # segment direction (1, W, 2)
    ox, oy = o[:, None, 0], o[:, None, 1]
    dx, dy = d[:, None, 0], d[:, None, 1]
    denom = dx * e[..., 1] - dy * e[..., 0]
    wx, wy = p0[..., 0] - ox, p0[..., 1] - oy
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * e[..., 1] - wy * e[..., 0]) / denom
        s = (wx * dy - wy * dx) / denom
    z = o[:, None, 2] + t * d[:, None, 2]
    height = walls[None, :, 4]
    hit = (np.abs(denom) > _EPS) & (s >= 0.0) & (s <= 1.0) & (z >= 0.0) & (z <= height)
    return _positive(np.where(hit, t, np.inf))


def _boxes(o: np.ndarray, d: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Slab method; a ray starting inside a box hits its far side."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d  # +-inf for axis-parallel rays, handled by the slab comparisons
        t1 = (boxes[None, :, 0:3] - o[:, None, :]) * inv[:, None, :]
        t2 = (boxes[None, :, 3:6] - o[:, None, :]) * inv[:, None, :]
        # 0 * inf = nan where a parallel ray lies on a slab plane: that axis does not bound
        # (fmax/fmin skip nan, as nanmax/nanmin would, without their copies).
        lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
        t_near = np.fmax(np.fmax(lo[..., 0], lo[..., 1]), lo[..., 2])
        t_far = np.fmin(np.fmin(hi[..., 0], hi[..., 1]), hi[..., 2])
    hit = t_far >= np.maximum(t_near, 0.0)
    t = np.where(t_near > _EPS, t_near, t_far)
    return _positive(np.where(hit, t, np.inf))


def _cylinders(o: np.ndarray, d: np.ndarray, cyl: np.ndarray) -> np.ndarray:
    cx, cy, r = cyl[None, :, 0], cyl[None, :, 1], cyl[None, :, 2]
    zmin, zmax = cyl[None, :, 3], cyl[None, :, 4]
    fx, fy = o[:, None, 0] - cx, o[:, None, 1] - cy
    dx, dy, dz = d[:, None, 0], d[:, None, 1], d[:, None, 2]
    a = dx * dx + dy * dy
    b = 2.0 * (fx * dx + fy * dy)
    c = fx * fx + fy * fy - r * r
    disc = b * b - 4.0 * a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        near = (-b - root) / (2.0 * a)
        far = (-b + root) / (2.0 * a)
    side = np.full(near.shape, np.inf)
    ok = (disc >= 0.0) & (a > _EPS)
    for t in (far, near):  # near last so it wins where both are valid
        z = o[:, None, 2] + t * dz
        valid = ok & (t > _EPS) & (z >= zmin) & (z <= zmax)
        side = np.where(valid & (t < side), t, side)
    caps = np.full(near.shape, np.inf)
    for plane in (zmin, zmax):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (plane - o[:, None, 2]) / dz
            px, py = fx + t * dx, fy + t * dy
        valid = (np.abs(dz) > _EPS) & (t > _EPS) & (px * px + py * py <= r * r)
        caps = np.where(valid & (t < caps), t, caps)
    return _positive(np.minimum(side, caps))
