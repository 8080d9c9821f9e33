"""Watertight triangle meshes of the 17 RED object classes, built from parameters.

Everything here is plain numpy: a few surface generators (surface of revolution,
bevelled extrusion of a 2-D outline with holes, a thin parametric slab, a
subdivided box) that emit closed, consistently wound triangle meshes, and one
function per object class that composes them. No randomness, no external mesh
files: the same parameters give the same vertices bit for bit.

Conventions: builders work in millimetres (the numbers read like a drawing),
:func:`build_shape` converts to metres, rescales each axis so the axis-aligned
bounding box (AABB) matches the design extents exactly, and moves the AABB
centre to the origin. Resting pose: +z up, the object standing on its base.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence

import numpy as np
import trimesh

from redsim.errors import AssetError

Array = np.ndarray

# --------------------------------------------------------------------------------------
# Mesh assembly
# --------------------------------------------------------------------------------------


class MeshBuilder:
    """Accumulates vertices and triangles; quads are split along a fixed diagonal."""

    def __init__(self) -> None:
        self._vertices: list[Array] = []
        self._faces: list[tuple[int, int, int]] = []
        self._count = 0

    def add_vertices(self, points: Array) -> Array:
        """Append ``(n, 3)`` points; return their indices with the same leading shape."""
        pts = np.asarray(points, dtype=np.float64)
        flat = pts.reshape(-1, 3)
        idx = np.arange(self._count, self._count + len(flat), dtype=np.int64)
        self._vertices.append(flat)
        self._count += len(flat)
        return idx.reshape(pts.shape[:-1])

    def tri(self, a: int, b: int, c: int) -> None:
        """Add a triangle (counter-clockwise seen from outside); degenerate ones are dropped."""
        if a != b and b != c and a != c:
            self._faces.append((int(a), int(b), int(c)))

    def quad(self, a: int, b: int, c: int, d: int) -> None:
        """Add the quad a-b-c-d (counter-clockwise seen from outside) as two triangles."""
        self.tri(a, b, c)
        self.tri(a, c, d)

    def faces_since(self, start: int) -> slice:
        """Slice of the faces added after ``start`` faces existed."""
        return slice(start, len(self._faces))

    @property
    def num_faces(self) -> int:
        """Number of triangles so far."""
        return len(self._faces)

    def flip(self, faces: slice) -> None:
        """Reverse the winding of a range of faces."""
        for i in range(*faces.indices(len(self._faces))):
            a, b, c = self._faces[i]
            self._faces[i] = (a, c, b)

    def mesh(self) -> trimesh.Trimesh:
        """The accumulated mesh, unreferenced vertices removed, nothing else merged."""
        vertices = np.concatenate(self._vertices, axis=0)
        faces = np.asarray(self._faces, dtype=np.int64)
        used = np.zeros(len(vertices), dtype=bool)
        used[faces.ravel()] = True
        remap = np.cumsum(used) - 1
        return trimesh.Trimesh(vertices[used], remap[faces], process=False)


def _check_closed(mesh: trimesh.Trimesh, what: str) -> None:
    if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
        raise AssetError(
            f"{what}: generated mesh is not a closed outward-wound volume "
            f"(watertight={mesh.is_watertight}, winding={mesh.is_winding_consistent}, "
            f"volume={mesh.volume:.3g})"
        )


# --------------------------------------------------------------------------------------
# 2-D helpers
# --------------------------------------------------------------------------------------


def _cross2(a: Array, b: Array) -> Array:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def signed_area(poly: Array) -> float:
    """Shoelace area of a closed polygon; positive when counter-clockwise."""
    p = np.asarray(poly)
    return 0.5 * float(np.sum(_cross2(p, np.roll(p, -1, axis=0))))


def fillet(corners: Sequence[tuple[float, float, float]], segments: int = 4) -> Array:
    """Round the corners of a closed polygon.

    ``corners`` holds ``(x, y, radius)``; each corner is replaced by a circular
    arc of ``segments`` pieces tangent to both adjacent edges (radius 0 keeps the
    sharp corner). Radii must leave the edges long enough for both tangent points.
    """
    pts = np.array([(c[0], c[1]) for c in corners], dtype=np.float64)
    radii = [float(c[2]) for c in corners]
    n = len(pts)
    out: list[Array] = []
    for i in range(n):
        p, prev, nxt = pts[i], pts[i - 1], pts[(i + 1) % n]
        r = radii[i]
        if r <= 0:
            out.append(p)
            continue
        d1 = (p - prev) / np.linalg.norm(p - prev)
        d2 = (nxt - p) / np.linalg.norm(nxt - p)
        turn = math.atan2(_cross2(d1, d2), float(np.dot(d1, d2)))
        if abs(turn) < 1e-9:
            out.append(p)
            continue
        t = r * math.tan(abs(turn) / 2)
        start = p - d1 * t
        left = np.array([-d1[1], d1[0]])
        centre = start + left * r * math.copysign(1.0, turn)
        a0 = math.atan2(*(start - centre)[::-1])
        for k in range(segments + 1):
            a = a0 + turn * k / segments
            out.append(centre + r * np.array([math.cos(a), math.sin(a)]))
    return np.array(out)


def rounded_rect(w: float, h: float, r: float, segments: int = 4) -> Array:
    """Counter-clockwise rectangle centred at the origin with corner radius ``r``."""
    x, y = w / 2, h / 2
    return fillet([(-x, -y, r), (x, -y, r), (x, y, r), (-x, y, r)], segments)


def offset_left(poly: Array, distance: float) -> Array:
    """Miter offset of a closed polyline to the left of its direction of travel.

    For a counter-clockwise outline that is inwards, for a clockwise hole it is
    into the surrounding material. Valid while ``distance`` is below every convex
    fillet radius (no edge collapses).
    """
    p = np.asarray(poly, dtype=np.float64)
    if distance == 0:
        return p.copy()
    e_in = p - np.roll(p, 1, axis=0)
    e_out = np.roll(p, -1, axis=0) - p
    e_in /= np.linalg.norm(e_in, axis=1, keepdims=True)
    e_out /= np.linalg.norm(e_out, axis=1, keepdims=True)
    n_in = np.stack([-e_in[:, 1], e_in[:, 0]], axis=1)
    n_out = np.stack([-e_out[:, 1], e_out[:, 0]], axis=1)
    miter = (n_in + n_out) / (1.0 + np.sum(n_in * n_out, axis=1, keepdims=True))
    return p + distance * miter


def _point_in_triangle(pts: Array, a: Array, b: Array, c: Array) -> Array:
    """Which of ``pts`` lie inside or on the counter-clockwise triangle a-b-c."""
    eps = -1e-12
    return (
        (_cross2(b - a, pts - a) >= eps)
        & (_cross2(c - b, pts - b) >= eps)
        & (_cross2(a - c, pts - c) >= eps)
    )


def _bridge_holes(points: Array, outer: list[int], holes: list[list[int]]) -> list[int]:
    """Merge holes into the outline with bridge edges (Eberly's method)."""
    ring = list(outer)
    for hole in sorted(holes, key=lambda h: -float(points[h, 0].max())):
        m_pos = int(np.argmax(points[hole, 0]))
        m = hole[m_pos]
        mx, my = points[m]
        best_x, best_edge = math.inf, -1
        for k in range(len(ring)):
            a, b = points[ring[k]], points[ring[(k + 1) % len(ring)]]
            if (a[1] - my) * (b[1] - my) > 0 or a[1] == b[1]:
                continue
            x = a[0] + (my - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
            if mx <= x < best_x:
                best_x, best_edge = x, k
        if best_edge < 0:
            raise AssetError("polygon hole is not inside its outline")
        ka, kb = best_edge, (best_edge + 1) % len(ring)
        k_vis = ka if points[ring[ka], 0] > points[ring[kb], 0] else kb
        # A reflex vertex inside triangle (M, I, P) would block the bridge: take the one
        # with the smallest angle to the ray instead.
        mpt, ipt, ppt = points[m], np.array([best_x, my]), points[ring[k_vis]]
        tri = (mpt, ipt, ppt) if _cross2(ipt - mpt, ppt - mpt) > 0 else (mpt, ppt, ipt)
        best_angle = math.inf
        for k in range(len(ring)):
            q = points[ring[k]]
            prev, nxt = points[ring[k - 1]], points[ring[(k + 1) % len(ring)]]
            if _cross2(q - prev, nxt - q) > 0 or k == k_vis:
                continue
            if _point_in_triangle(q[None], *tri)[0] and q[0] > mx:
                angle = abs(math.atan2(q[1] - my, q[0] - mx))
                if angle < best_angle:
                    best_angle, k_vis = angle, k
        hole_loop = hole[m_pos:] + hole[: m_pos + 1]
        ring = ring[: k_vis + 1] + hole_loop + ring[k_vis:]
    return ring


def triangulate(outer: Array, holes: Sequence[Array] = ()) -> tuple[Array, Array]:
    """Triangulate a simple polygon with holes by ear clipping.

    ``outer`` must be counter-clockwise, each hole clockwise. Returns the stacked
    points ``(n, 2)`` (outer first, then holes in order) and counter-clockwise
    triangles ``(m, 3)`` indexing them.
    """
    points = np.concatenate([np.asarray(outer)] + [np.asarray(h) for h in holes], axis=0)
    n_outer = len(outer)
    outer_idx = list(range(n_outer))
    hole_idx: list[list[int]] = []
    start = n_outer
    for h in holes:
        hole_idx.append(list(range(start, start + len(h))))
        start += len(h)
    ring = _bridge_holes(points, outer_idx, hole_idx) if holes else outer_idx
    triangles: list[tuple[int, int, int]] = []
    guard = 0
    i = 0
    while len(ring) > 3:
        n = len(ring)
        guard += 1
        if guard > 4 * n * n + 100:
            raise AssetError("ear clipping failed: polygon is not simple")
        ia, ib, ic = ring[(i - 1) % n], ring[i % n], ring[(i + 1) % n]
        a, b, c = points[ia], points[ib], points[ic]
        if _cross2(b - a, c - b) <= 1e-12:
            i += 1
            continue
        others = [k for k in ring if k not in (ia, ib, ic)]
        if others:
            cand = points[others]
            same = np.all(cand == a, axis=1) | np.all(cand == b, axis=1) | np.all(cand == c, axis=1)
            if np.any(_point_in_triangle(cand[~same], a, b, c)):
                i += 1
                continue
        triangles.append((ia, ib, ic))
        del ring[i % n]
        guard = 0
    triangles.append((ring[0], ring[1], ring[2]))
    return points, np.array(triangles, dtype=np.int64)


# --------------------------------------------------------------------------------------
# 3-D generators
# --------------------------------------------------------------------------------------


def uniform_angles(n: int) -> Array:
    """``n`` angles evenly spaced over [0, 2 pi), starting at 0."""
    return 2.0 * math.pi * np.arange(n) / n


def revolve(
    builder: MeshBuilder,
    profile: Array,
    angles: Array,
    *,
    closed: bool = False,
    skip: set[tuple[int, int]] | None = None,
) -> Array:
    """Surface of revolution about +z of an ``(r, z)`` profile.

    An open profile must start and end on the axis (r = 0), running from the
    bottom outwards so the surface faces out; a ``closed`` profile (a ring, e.g.
    tape) runs counter-clockwise in the (r, z) plane. ``skip`` holds (profile
    segment, angle segment) quads to leave open for stitching. Returns the
    vertex index grid ``(len(profile), len(angles))`` (poles repeat one index).
    """
    prof = np.asarray(profile, dtype=np.float64)
    n_p, n_a = len(prof), len(angles)
    grid = np.empty((n_p, n_a), dtype=np.int64)
    cos, sin = np.cos(angles), np.sin(angles)
    for i, (r, z) in enumerate(prof):
        if r == 0.0:
            grid[i, :] = builder.add_vertices(np.array([[0.0, 0.0, z]]))[0]
        else:
            ring = np.stack([r * cos, r * sin, np.full(n_a, z)], axis=1)
            grid[i, :] = builder.add_vertices(ring)
    skip = skip or set()
    segments = n_p if closed else n_p - 1
    for i in range(segments):
        i2 = (i + 1) % n_p
        for j in range(n_a):
            if (i, j) in skip:
                continue
            j2 = (j + 1) % n_a
            builder.quad(grid[i, j], grid[i, j2], grid[i2, j2], grid[i2, j])
    return grid


def _frame_matrix(axis: str) -> Array:
    """Rotation taking local (u, v, t) to (x, y, z) for an extrusion along ``axis``."""
    if axis == "z":
        return np.eye(3)
    if axis == "y":  # u = x, v = z, t = -y
        return np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    raise ValueError(f"unsupported extrusion axis {axis!r}")


def loft(
    builder: MeshBuilder,
    outer: Array,
    holes: Sequence[Array],
    layers: Sequence[tuple[float, float]],
    axis: str = "z",
) -> None:
    """Extrude a 2-D outline (with holes) through layers ``(t, inset)``.

    Each layer is the outline offset inwards (holes outwards) by ``inset`` at
    height ``t``; the first and last layers are closed by triangulated caps.
    Layers ``(0, r), (r - r cos a, r sin a) ...`` give rounded edges. For
    ``axis="y"`` the outline lies in the x-z plane (u = x, v = z).
    """
    if signed_area(outer) <= 0 or any(signed_area(h) >= 0 for h in holes):
        raise AssetError("loft: outline must be counter-clockwise and holes clockwise")
    rot = _frame_matrix(axis)
    rings = [np.asarray(outer)] + [np.asarray(h) for h in holes]
    grids: list[Array] = []  # per ring: (n_layers, n_ring) vertex indices
    for ring in rings:
        idx = []
        for t, inset in layers:
            p2 = offset_left(ring, inset)
            p3 = np.column_stack([p2, np.full(len(p2), t)]) @ rot.T
            idx.append(builder.add_vertices(p3))
        grids.append(np.array(idx))
    for g in grids:
        n = g.shape[1]
        for layer in range(len(layers) - 1):
            for k in range(n):
                k2 = (k + 1) % n
                builder.quad(g[layer, k], g[layer, k2], g[layer + 1, k2], g[layer + 1, k])
    for layer, top in ((0, False), (len(layers) - 1, True)):
        inset = layers[layer][1]
        cap_rings = [offset_left(r, inset) for r in rings]
        _, tris = triangulate(cap_rings[0], cap_rings[1:])
        lookup = np.concatenate([g[layer] for g in grids])
        for a, b, c in lookup[tris]:
            if top:
                builder.tri(a, b, c)
            else:
                builder.tri(a, c, b)


def rounded_layers(
    t0: float, t1: float, radius: float, steps: int = 3
) -> list[tuple[float, float]]:
    """Loft layers from ``t0`` to ``t1`` with quarter-circle rounded edges of ``radius``."""
    bottom = [
        (t0 + radius - radius * math.sin(a), radius - radius * math.cos(a))
        for a in np.linspace(math.pi / 2, 0.0, steps + 1)
    ]
    top = [(t1 - (t - t0), inset) for t, inset in reversed(bottom)]
    return bottom + top


def slab(
    builder: MeshBuilder,
    xs: Array,
    y_lo: Array,
    y_hi: Array,
    z_bottom: Array,
    z_top: Array,
) -> None:
    """A thin solid over a strip: ``x = xs[i]``, ``y`` from ``y_lo[i]`` to ``y_hi[i]``.

    ``z_bottom`` and ``z_top`` are ``(len(xs), nv)`` heights across the strip;
    ``z_top > z_bottom`` everywhere. Used for cutlery.
    """
    nu, nv = z_top.shape
    frac = np.linspace(0.0, 1.0, nv)
    ys = y_lo[:, None] + (y_hi - y_lo)[:, None] * frac[None, :]
    xg = np.broadcast_to(xs[:, None], (nu, nv))
    top = builder.add_vertices(np.stack([xg, ys, z_top], axis=-1))
    bot = builder.add_vertices(np.stack([xg, ys, z_bottom], axis=-1))
    for i in range(nu - 1):
        for j in range(nv - 1):
            builder.quad(top[i, j], top[i + 1, j], top[i + 1, j + 1], top[i, j + 1])
            builder.quad(bot[i, j], bot[i, j + 1], bot[i + 1, j + 1], bot[i + 1, j])
    loop = (
        [(i, 0) for i in range(nu - 1)]
        + [(nu - 1, j) for j in range(nv - 1)]
        + [(i, nv - 1) for i in range(nu - 1, 0, -1)]
        + [(0, j) for j in range(nv - 1, 0, -1)]
    )
    for k in range(len(loop)):
        p, q = loop[k], loop[(k + 1) % len(loop)]
        builder.quad(int(bot[p]), int(bot[q]), int(top[q]), int(top[p]))


def grid_box(
    builder: MeshBuilder,
    coords: Sequence[Array],
    displace: Callable[[Array, Array], Array],
) -> None:
    """Surface of a box subdivided at ``coords`` (per axis, ascending), then displaced.

    ``displace(points, normals_sum)`` returns new positions; ``normals_sum`` is the
    sum of the outward normals of the box faces each point lies on.
    """
    shape = tuple(len(c) for c in coords)
    index: dict[tuple[int, int, int], int] = {}
    pts: list[tuple[float, float, float]] = []
    normals: list[Array] = []
    lo = [0, 0, 0]
    hi = [s - 1 for s in shape]

    def vid(ijk: tuple[int, int, int]) -> int:
        if ijk not in index:
            index[ijk] = len(pts)
            pts.append(tuple(float(coords[a][ijk[a]]) for a in range(3)))  # type: ignore[arg-type]
            n = np.zeros(3)
            for a in range(3):
                if ijk[a] == lo[a]:
                    n[a] -= 1.0
                elif ijk[a] == hi[a]:
                    n[a] += 1.0
            normals.append(n)
        return index[ijk]

    quads: list[tuple[int, int, int, int]] = []
    for axis in range(3):
        a1, a2 = (axis + 1) % 3, (axis + 2) % 3  # (a1, a2, axis) is right-handed
        for side, fixed in ((+1, hi[axis]), (-1, lo[axis])):
            for i in range(shape[a1] - 1):
                for j in range(shape[a2] - 1):
                    corners = []
                    for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        ijk = [0, 0, 0]
                        ijk[axis], ijk[a1], ijk[a2] = fixed, i + di, j + dj
                        corners.append(vid((ijk[0], ijk[1], ijk[2])))
                    if side < 0:
                        corners = corners[::-1]
                    quads.append((corners[0], corners[1], corners[2], corners[3]))
    new = displace(np.array(pts), np.array(normals))
    base = builder.add_vertices(new)
    for a, b, c, d in quads:
        builder.quad(base[a], base[b], base[c], base[d])


# --------------------------------------------------------------------------------------
# Small geometric helpers
# --------------------------------------------------------------------------------------


def _arc(cx: float, cz: float, r: float, a0: float, a1: float, n: int) -> list[tuple[float, float]]:
    """Points on a circular arc in the (r, z) plane from angle a0 to a1 [rad], inclusive."""
    return [(cx + r * math.cos(a), cz + r * math.sin(a)) for a in np.linspace(a0, a1, n + 1)]


def _bezier(p: Sequence[tuple[float, float]], n: int) -> Array:
    """Cubic Bezier through four control points, ``n + 1`` samples."""
    t = np.linspace(0.0, 1.0, n + 1)[:, None]
    c = np.asarray(p, dtype=np.float64)
    return (
        (1 - t) ** 3 * c[0] + 3 * (1 - t) ** 2 * t * c[1] + 3 * (1 - t) * t**2 * c[2] + t**3 * c[3]
    )


def _smoothstep(x: Array, a: float, b: float) -> Array:
    s = np.clip((x - a) / (b - a), 0.0, 1.0)
    return s * s * (3 - 2 * s)


# --------------------------------------------------------------------------------------
# The 17 objects (millimetres; z up; roughly centred, build_shape recentres)
# --------------------------------------------------------------------------------------


def _cube(d: Array) -> MeshBuilder:
    """Wooden toy block: a cube with rounded edges."""
    b = MeshBuilder()
    loft(b, rounded_rect(d[0], d[1], 5.0), [], rounded_layers(0.0, d[2], 4.0))
    return b


def _stapler(d: Array) -> MeshBuilder:
    """Desk stapler: base plate, hinge and arm in one side profile, with the jaw slot."""
    length, width, height = d
    x, h = length / 2, height
    outline = fillet(
        [
            (-x, 0.0, 6.0),
            (x, 0.0, 5.0),
            (x, 10.0, 5.0),
            (-0.27 * length, 13.0, 6.0),
            (-0.27 * length, 27.0, 6.0),
            (x - 3.0, 29.0, 5.0),
            (x, 40.0, 5.0),
            (x - 15.0, h - 2.0, 12.0),
            (-x + 7.0, h, 10.0),
            (-x, h - 10.0, 6.0),
        ],
        segments=4,
    )
    b = MeshBuilder()
    loft(b, outline, [], rounded_layers(-width / 2, width / 2, 4.0), axis="y")
    return b


def _mug_profile(
    r_out: float, height: float, wall: float, bottom: float, z_attach: Sequence[float]
) -> list[tuple[float, float]]:
    """Mug (r, z) profile: base, outer wall (with rings at the handle joints), rim, cavity."""
    r_in = r_out - wall
    prof = [(0.0, 0.0), (r_out - 2.0, 0.0)]
    prof += _arc(r_out - 2.0, 2.0, 2.0, -math.pi / 2, 0.0, 3)[1:]
    prof += [(r_out, z) for z in z_attach]
    rim = height - wall / 2
    prof += _arc(r_out - wall / 2, rim, wall / 2, 0.0, math.pi, 6)
    prof += [(r_in, bottom + 3.0)]
    prof += _arc(r_in - 3.0, bottom + 3.0, 3.0, 0.0, -math.pi / 2, 3)[1:]
    prof += [(0.0, bottom)]
    return prof


def _cup(d: Array) -> MeshBuilder:
    """Ceramic mug: hollow body (open top) and a D-shaped handle fused to the wall."""
    depth_y, height = d[1], d[2]
    r_out = depth_y / 2
    reach = d[0] - depth_y  # handle reach beyond the body [mm]
    wall, bottom = 4.0, 7.0
    half_w, half_t = 6.0, 4.0  # handle cross-section: 12 mm wide, 8 mm thick
    z_up, z_lo = 0.78 * height, 0.26 * height
    joints = [z_lo - half_t, z_lo, z_lo + half_t, z_up - half_t, z_up, z_up + half_t]
    prof = _mug_profile(r_out, height, wall, bottom, joints)
    theta = math.asin(half_w / r_out)
    base = uniform_angles(48)
    angles = np.sort(
        np.concatenate(
            [
                [0.0, theta, 2 * math.pi - theta],
                base[(base > theta + 0.05) & (base < 2 * math.pi - theta - 0.05)],
            ]
        )
    )
    i_lo = prof.index((r_out, z_lo - half_t))
    i_up = prof.index((r_out, z_up - half_t))
    j_minus, j0, j_plus = len(angles) - 1, 0, 1  # angles -theta, 0, +theta
    skip = {(i, j) for i in (i_lo, i_lo + 1, i_up, i_up + 1) for j in (j_minus, j0)}
    b = MeshBuilder()
    grid = revolve(b, np.array(prof), angles, skip=skip)

    def hole_ring(i: int) -> list[int]:
        """The 8 wall vertices around a joint, ordered like the tube cross-section."""
        return [
            grid[i, j_minus], grid[i, j0], grid[i, j_plus], grid[i + 1, j_plus],
            grid[i + 2, j_plus], grid[i + 2, j0], grid[i + 2, j_minus], grid[i + 1, j_minus],
        ]  # fmt: skip

    # Handle centre line in the x-z plane: out from the upper joint, a half ellipse, back in.
    x0, gap = r_out, 3.0
    semi_x = reach - gap - half_t
    semi_z = (z_up - z_lo) / 2
    zc = (z_up + z_lo) / 2
    centre: list[tuple[float, float, float, float]] = []  # x, z, normal x, normal z
    for s in np.linspace(0.0, 1.0, 3)[1:]:
        centre.append((x0 + gap * s, z_up, 0.0, 1.0))
    for a in np.linspace(math.pi / 2, -math.pi / 2, 17)[1:-1]:
        px, pz = x0 + gap + semi_x * math.cos(a), zc + semi_z * math.sin(a)
        nx, nz = math.cos(a) / semi_x, math.sin(a) / semi_z
        norm = math.hypot(nx, nz)
        centre.append((px, pz, nx / norm, nz / norm))
    for s in np.linspace(1.0, 0.0, 3)[:-1]:
        centre.append((x0 + gap * s, z_lo, 0.0, -1.0))
    # Cross-section: 8 points, a rectangle with edge midpoints at the joints, an ellipse inside.
    square = [(-1, -1), (0, -1), (1, -1), (1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0)]
    ellipse = [(math.cos(a), math.sin(a)) for a in (np.arange(8) * math.pi / 4 - 3 * math.pi / 4)]
    rings: list[list[int]] = [hole_ring(i_up)]
    for k, (px, pz, nx, nz) in enumerate(centre):
        blend = min(1.0, (k + 1) / 2, (len(centre) - k) / 2)
        pts = []
        for (sy, st), (ey, et) in zip(square, ellipse, strict=True):
            cy = (1 - blend) * sy + blend * ey
            ct = (1 - blend) * st + blend * et
            # Orient the section so that +t is the outward normal at the upper joint.
            pts.append((px + half_t * ct * nx, half_w * cy, pz + half_t * ct * nz))
        rings.append(list(b.add_vertices(np.array(pts))))
    lower = hole_ring(i_lo)
    rings.append([lower[k] for k in (6, 5, 4, 3, 2, 1, 0, 7)])
    start = b.num_faces
    for r0, r1 in itertools.pairwise(rings):
        for k in range(8):
            k2 = (k + 1) % 8
            b.quad(r0[k], r0[k2], r1[k2], r1[k])
    handle = b.faces_since(start)
    if not b.mesh().is_winding_consistent:
        b.flip(handle)
    return b


def _orange(d: Array) -> MeshBuilder:
    """Orange: a slightly oblate sphere with a flat spot to rest on and a navel dimple on top.

    The flat spot (about 20 mm across, as a real orange settles on) keeps it from
    rolling away on a flat table.
    """
    flat = 1.2  # depth of the flat spot [mm]
    rx, rz = d[0] / 2, (d[2] + flat) / 2
    z_floor = -rz + flat
    r_floor = rx * math.sqrt(1.0 - (z_floor / rz) ** 2)
    prof = [(0.0, z_floor), (0.6 * r_floor, z_floor)]
    for a in np.linspace(-math.pi / 2, math.pi / 2, 25)[1:-1]:
        if rz * math.sin(a) > z_floor + 0.3:
            prof.append((rx * math.cos(a), rz * math.sin(a)))
    top = prof[-1]
    prof += [(top[0] * 0.45, rz - 0.6), (0.0, rz - 1.2)]
    b = MeshBuilder()
    revolve(b, np.array(prof), uniform_angles(40))
    return b


def _tape(d: Array) -> MeshBuilder:
    """Packing-tape roll: a cardboard core ring and the slightly inset tape layers."""
    r_out, height = d[0] / 2, d[2]
    r_in, r_core = 38.0, 41.0
    prof = [
        (r_in, 0.0), (r_core, 0.0), (r_core + 0.4, 0.6), (r_out - 0.8, 0.6),
        (r_out, 1.4), (r_out, height - 1.4), (r_out - 0.8, height - 0.6),
        (r_core + 0.4, height - 0.6), (r_core, height), (r_in, height),
    ]  # fmt: skip
    b = MeshBuilder()
    revolve(b, np.array(prof), uniform_angles(64), closed=True)
    return b


def _bowl(d: Array) -> MeshBuilder:
    """Cereal bowl: foot ring, flared wall (5 mm), rounded rim, open cavity."""
    r_rim, height = d[0] / 2, d[2]
    wall = 5.0
    outer = _bezier(
        [(40.0, 0.0), (58.0, 0.0), (r_rim - 3.0, 0.3 * height), (r_rim, height - wall / 2)], 10
    )
    tang = np.gradient(outer, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    inner = outer + wall * np.stack([-tang[:, 1], tang[:, 0]], axis=1)
    prof = [(0.0, 2.0), (35.0, 2.0), (36.5, 0.0)]
    prof += [tuple(p) for p in outer]
    prof += _arc(r_rim - wall / 2, height - wall / 2, wall / 2, 0.0, math.pi, 6)[1:-1]
    prof += [tuple(p) for p in inner[::-1] if p[1] > wall + 2.0]
    prof += [(0.0, wall + 2.0)]
    b = MeshBuilder()
    revolve(b, np.array(prof), uniform_angles(48))
    return b


def _box(d: Array) -> MeshBuilder:
    """Cardboard tea box: a rectangular box with slightly rounded edges."""
    b = MeshBuilder()
    loft(b, rounded_rect(d[0], d[1], 2.0, 2), [], rounded_layers(0.0, d[2], 1.5, 2))
    return b


def _cola(d: Array) -> MeshBuilder:
    """Beverage can: domed bottom on a foot ring, straight wall, necked top, recessed lid."""
    r, h = d[0] / 2, d[2]
    prof = [
        (0.0, 9.0), (12.0, 7.5), (20.0, 4.5), (24.0, 1.0), (25.0, 0.0), (26.5, 0.3),
        (29.5, 2.5), (r - 0.5, 7.5), (r, 10.0), (r, h - 14.0), (r - 1.5, h - 9.0),
        (r - 5.5, h - 4.0), (r - 5.5, h - 0.5), (r - 6.0, h), (r - 6.8, h),
        (r - 7.3, h - 0.8), (r - 7.6, h - 3.0), (0.0, h - 3.0),
    ]  # fmt: skip
    b = MeshBuilder()
    revolve(b, np.array(prof), uniform_angles(48))
    return b


def _chip_jar(d: Array) -> MeshBuilder:
    """Pringles-style chip tube: a tall cylinder with a metal base rim and a plastic lid."""
    r_lid, h = d[0] / 2, d[2]
    r = r_lid - 1.0
    prof = [
        (0.0, 0.0), (r - 1.5, 0.0), (r, 1.5), (r, h - 11.0), (r_lid, h - 10.0),
        (r_lid, h - 1.5), (r_lid - 1.5, h), (0.0, h),
    ]  # fmt: skip
    b = MeshBuilder()
    revolve(b, np.array(prof), uniform_angles(48))
    return b


def _juice(d: Array) -> MeshBuilder:
    """Gable-top juice carton: square body, pitched roof and the sealed fin on top."""
    x, w, h = d[0] / 2, d[1], d[2]
    fin_h, fin_t = 10.0, 1.6
    eave = h - fin_h - 22.0
    outline = fillet(
        [
            (-x, 0.0, 1.2), (x, 0.0, 1.2), (x, eave, 1.2), (fin_t, h - fin_h, 0.0),
            (fin_t, h, 1.0), (-fin_t, h, 1.0), (-fin_t, h - fin_h, 0.0), (-x, eave, 1.2),
        ],
        segments=2,
    )  # fmt: skip
    b = MeshBuilder()
    loft(b, outline, [], rounded_layers(-w / 2, w / 2, 0.8, 2), axis="y")
    return b


def _sugar_jar(d: Array) -> MeshBuilder:
    """Sugar jar: rounded body, shoulder and neck, a wider screw lid with a rounded top."""
    r_lid, h = d[0] / 2, d[2]
    r = r_lid - 1.5
    lid_h = 17.0
    neck_z = h - lid_h
    prof = [(0.0, 0.0), (r - 3.0, 0.0)]
    prof += _arc(r - 3.0, 3.0, 3.0, -math.pi / 2, 0.0, 3)[1:]
    prof += [(r, neck_z - 18.0)]
    prof += [
        tuple(p)
        for p in _bezier(
            [(r, neck_z - 18.0), (r, neck_z - 8.0), (r - 5.0, neck_z - 5.0), (r - 5.0, neck_z)], 6
        )[1:]
    ]
    prof += [(r_lid - 0.8, neck_z), (r_lid, neck_z + 0.8), (r_lid, h - 2.5)]
    prof += _arc(r_lid - 2.5, h - 2.5, 2.5, 0.0, math.pi / 2, 3)[1:]
    prof += [(0.0, h)]
    b = MeshBuilder()
    revolve(b, np.array(prof), uniform_angles(48))
    return b


def _spoon(d: Array) -> MeshBuilder:
    """Table spoon: a dished oval bowl, a narrow neck and a handle arching up from its end.

    A 3 mm sheet; it rests on the bowl bottom and the handle end.
    """
    length, width, height = d
    thick = 3.0
    bowl_len, bowl_half, end_half = 58.0, width / 2, 6.0
    neck = length - bowl_len
    u = np.concatenate(
        [
            np.linspace(0.0, 6.0, 5)[:-1],
            np.linspace(6.0, length - 6.0, 60),
            np.linspace(length - 6.0, length, 5)[1:],
        ]
    )
    # Half-width: rounded handle end, taper to the neck, elliptic bowl.
    end_cap = end_half * np.sqrt(np.clip(1 - ((u - end_half) / end_half) ** 2, 0.0, 1.0))
    taper = end_half - (end_half - 3.2) * _smoothstep(u, 20.0, neck - 5.0)
    handle = np.where(u < end_half, end_cap, taper)
    bowl_c = length - bowl_len / 2
    ellipse = bowl_half * np.sqrt(np.clip(1 - ((u - bowl_c) / (bowl_len / 2)) ** 2, 0.0, 1.0))
    half = np.maximum(np.maximum(handle, ellipse), 0.8)
    v = np.linspace(-1.0, 1.0, 9)
    # Sheet mid-surface: the handle ramps up to the neck, the bowl is dished below its rim.
    dip = height - thick - 4.0
    arch = (dip + 4.0) * _smoothstep(u, 0.0, neck - 10.0) - 4.0 * _smoothstep(u, neck - 10.0, neck)
    rho2 = ((u[:, None] - bowl_c) / (bowl_len / 2)) ** 2 + v[None, :] ** 2
    dish = np.where((u[:, None] > neck) & (rho2 < 1.0), dip * (1.0 - rho2), 0.0)
    z_mid = arch[:, None] - dish
    b = MeshBuilder()
    slab(b, u, -half, half, z_mid - thick / 2, z_mid + thick / 2)
    return b


def _triangle(d: Array) -> MeshBuilder:
    """Toy triangular prism block: an equilateral triangle with rounded corners, lying flat."""
    r = 5.0
    side = d[0] + 2 * r * (math.sqrt(3) - 1)  # sharp-corner side giving the rounded extent
    hgt = side * math.sqrt(3) / 2
    outline = fillet([(-side / 2, -hgt / 3, r), (side / 2, -hgt / 3, r), (0.0, 2 * hgt / 3, r)], 6)
    b = MeshBuilder()
    loft(b, outline, [], rounded_layers(0.0, d[2], 2.5, 3))
    return b


def _knife(d: Array) -> MeshBuilder:
    """Table knife: a thick rounded handle, a bolster, a 2.6 mm blade with a curved spine."""
    length, width, height = d
    handle_len, blade_t = 0.45 * length, 2.6
    u = np.concatenate(
        [
            np.linspace(0.0, 5.0, 4)[:-1],
            np.linspace(5.0, length - 8.0, 60),
            np.linspace(length - 8.0, length, 6)[1:],
        ]
    )
    edge_y = -width / 2
    # Handle: 15 mm wide with a rounded butt; blade: straight edge, spine curving to the tip.
    r_butt = 7.5
    butt = r_butt * np.sqrt(np.clip(1 - ((u - r_butt) / r_butt) ** 2, 0.0, 1.0))
    handle_half = np.where(u < r_butt, butt, r_butt)
    handle_centre = edge_y + r_butt + 1.0
    blade_s = np.clip((u - handle_len) / (length - handle_len), 0.0, 1.0)
    spine = edge_y + width * np.sqrt(np.clip(1 - blade_s**2, 0.0, 1.0)) ** 0.7
    in_blade = u > handle_len + 4.0
    y_lo = np.where(in_blade, edge_y, handle_centre - handle_half)
    y_hi = np.where(in_blade, np.maximum(spine, edge_y + 0.8), handle_centre + handle_half)
    y_lo = np.minimum(y_lo, y_hi - 0.8)
    nv = 9
    v = np.linspace(-1.0, 1.0, nv)
    crown = np.sqrt(np.clip(1 - v**2, 0.0, 1.0)) * 0.5 + 0.5  # rounded handle cross-section
    thick_h = np.where(u[:, None] <= handle_len + 4.0, height * crown[None, :], blade_t)
    taper = _smoothstep(u, handle_len - 2.0, handle_len + 4.0)[:, None]
    thick = (1 - taper) * thick_h + taper * blade_t
    thick = np.maximum(thick, blade_t)
    z_bot = np.zeros_like(thick)
    b = MeshBuilder()
    slab(b, u, y_lo, y_hi, z_bot, thick)
    return b


def _notebook(d: Array) -> MeshBuilder:
    """A6 notebook: two covers and a page block inset 1.2 mm on every edge."""
    t = d[2]
    c = 1.2  # cover thickness [mm]
    layers = [
        (0.0, 0.6), (0.25, 0.1), (0.6, 0.0), (c, 0.0), (c + 0.2, 1.2),
        (t - c - 0.2, 1.2), (t - c, 0.0), (t - 0.6, 0.0), (t - 0.25, 0.1), (t, 0.6),
    ]  # fmt: skip
    b = MeshBuilder()
    loft(b, rounded_rect(d[0], d[1], 4.0), [], layers)
    return b


def _rubik_cube(d: Array) -> MeshBuilder:
    """Rubik's cube: 3 x 3 cubies separated by V grooves, chamfered edges."""
    h = d[0] / 2
    cell = d[0] / 3
    g, depth, bevel = 0.7, 0.9, 1.0
    axis = np.array(
        [
            -h,
            -h + 1.5,
            -cell / 2 - g,
            -cell / 2,
            -cell / 2 + g,
            cell / 2 - g,
            cell / 2,
            cell / 2 + g,
            h - 1.5,
            h,
        ]
    )

    def displace(p: Array, n: Array) -> Array:
        out = p.copy()
        grooved = np.isclose(np.abs(p), cell / 2)
        on_faces = np.abs(n) > 0
        for a in range(3):
            others = [k for k in range(3) if k != a]
            in_groove = on_faces[:, a] & np.any(grooved[:, others], axis=1)
            out[in_groove, a] -= depth * n[in_groove, a]
        edge = on_faces.sum(axis=1) >= 2
        out[edge] -= bevel * 0.5 * n[edge]
        return out

    b = MeshBuilder()
    grid_box(b, [axis, axis, axis], displace)
    return b


def _laundry_liquid(d: Array) -> MeshBuilder:
    """Laundry detergent bottle: body with a see-through handle at the back, cap in front.

    The cap is its own closed shell standing flush on the neck (touching, not
    overlapping), so the mesh stays watertight and its volume exact.
    """
    length, depth, height = d
    x = length / 2
    cap_r, cap_h = 14.0, 20.0
    top = height - cap_h
    handle_top = top + 10.0
    outline = fillet(
        [
            (-x, 0.0, 10.0), (x, 0.0, 10.0), (x, top - 45.0, 20.0), (x - 10.0, top, 6.0),
            (x - 56.0, top, 4.0), (x - 66.0, handle_top, 6.0), (-x, handle_top, 12.0),
        ],
        segments=5,
    )  # fmt: skip
    hole = fillet(
        [
            (-x + 14.0, top - 38.0, 8.0),
            (-x + 14.0, top - 4.0, 8.0),
            (x - 68.0, top - 4.0, 8.0),
            (x - 68.0, top - 38.0, 8.0),
        ],
        segments=5,
    )
    b = MeshBuilder()
    loft(b, outline, [hole], rounded_layers(-depth / 2, depth / 2, 5.0, 3), axis="y")
    cap_x = x - 33.0
    prof = [(0.0, 0.0), (cap_r, 0.0), (cap_r, cap_h - 2.0)]
    prof += _arc(cap_r - 2.0, cap_h - 2.0, 2.0, 0.0, math.pi / 2, 3)[1:]
    prof += [(0.0, cap_h)]
    cap = MeshBuilder()
    revolve(cap, np.array(prof), uniform_angles(32))
    cap_mesh = cap.mesh()
    cap_idx = b.add_vertices(cap_mesh.vertices + np.array([cap_x, 0.0, top]))
    for f in cap_idx[cap_mesh.faces]:
        b.tri(*f)
    return b


BUILDERS: dict[str, Callable[[Array], MeshBuilder]] = {
    "cube": _cube,
    "stapler": _stapler,
    "cup": _cup,
    "orange": _orange,
    "tape": _tape,
    "bowl": _bowl,
    "box": _box,
    "cola": _cola,
    "chip_jar": _chip_jar,
    "juice": _juice,
    "sugar_jar": _sugar_jar,
    "spoon": _spoon,
    "triangle": _triangle,
    "knife": _knife,
    "notebook": _notebook,
    "rubik_cube": _rubik_cube,
    "laundry_liquid": _laundry_liquid,
}

MAX_AXIS_RESCALE = 0.03
"""Largest relative per-axis correction :func:`build_shape` may apply to reach the design extents."""


def build_shape(name: str, dimensions_m: Sequence[float]) -> trimesh.Trimesh:
    """The watertight visual mesh of object ``name`` in metres.

    The AABB equals ``dimensions_m`` (x, y, z) [m] and is centred on the origin.
    Raises :class:`AssetError` if the generated surface is not closed or needs a
    per-axis correction above :data:`MAX_AXIS_RESCALE`.
    """
    if name not in BUILDERS:
        raise AssetError(f"no mesh builder for object {name!r}")
    dims_mm = np.asarray(dimensions_m, dtype=np.float64) * 1000.0
    mesh = BUILDERS[name](dims_mm).mesh()
    _check_closed(mesh, name)
    v = mesh.vertices
    lo, hi = v.min(axis=0), v.max(axis=0)
    scale = dims_mm / (hi - lo)
    if np.any(np.abs(scale - 1.0) > MAX_AXIS_RESCALE):
        raise AssetError(
            f"{name}: builder extents {np.round(hi - lo, 2).tolist()} mm are too far from the "
            f"design {np.round(dims_mm, 2).tolist()} mm"
        )
    centred = (v - (lo + hi) / 2) * scale / 1000.0
    return trimesh.Trimesh(centred, mesh.faces.copy(), process=False)
