"""Meshes and poses for the viewer, in numpy only (no viser, no zenoh).

- Terrain: the TerrainGrid description (boxes per tile, tile frame) → one mesh per tile (the
  visible surface of its boxes), placed at the tile's grid origin; a checker floor under the grid.
- Robot: the Z1's own geoms (spheres, capsules, boxes of the MjSpec model, group
  ROBOT_GEOM_GROUP), grouped into three batches of scaled unit primitives (spheres, boxes,
  cylinders; a capsule is a cylinder and two spheres); `RobotPoser` runs mj_kinematics on a local
  MjData per watched env from the streamed qpos and returns every geom's world pose and the
  depth camera's pose.
- Colours: terrain tiles by type and level; colour maps for the depth image and terrain heights.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from prior_common.robot import constants as C
from prior_common.terrain.geometry import height_cells

# ----------------------------------------------------------------------------- primitive meshes

_BOX_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float32)
# 12 outward-facing triangles (counter-clockwise seen from outside) over the corner order above.
_BOX_FACES = np.array([
    [0, 1, 3], [0, 3, 2],  # -x
    [4, 6, 7], [4, 7, 5],  # +x
    [0, 4, 5], [0, 5, 1],  # -y
    [2, 3, 7], [2, 7, 6],  # +y
    [0, 2, 6], [0, 6, 4],  # -z
    [1, 5, 7], [1, 7, 3],  # +z
], dtype=np.uint32)


def box_mesh(half: np.ndarray, center: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One box (half extents (3,)) → (vertices (8, 3), faces (12, 3))."""
    v = _BOX_CORNERS * np.asarray(half, np.float32)
    if center is not None:
        v = v + np.asarray(center, np.float32)
    return v.astype(np.float32), _BOX_FACES.copy()


def uv_sphere(radius: float, n_lat: int = 10, n_lon: int = 16, z_offset_top: float = 0.0,
              z_offset_bottom: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A UV sphere; with z offsets the upper and lower hemispheres are moved apart (a capsule)."""
    half = max(n_lat // 2, 1)
    lats = np.linspace(0, math.pi / 2, half + 1)[1:]  # from the pole (excluded) to the equator
    rings = [(a, z_offset_top) for a in lats] + [(math.pi - a, z_offset_bottom) for a in lats[::-1]]
    lon = 2 * math.pi * np.arange(n_lon) / n_lon
    verts = [np.array([[0.0, 0.0, radius + z_offset_top]])]
    for a, dz in rings:
        verts.append(np.stack([radius * math.sin(a) * np.cos(lon), radius * math.sin(a) * np.sin(lon),
                               np.full(n_lon, radius * math.cos(a) + dz)], axis=1))
    verts.append(np.array([[0.0, 0.0, -radius + z_offset_bottom]]))
    v = np.concatenate(verts).astype(np.float32)
    top, bottom, nr = 0, v.shape[0] - 1, len(rings)
    j = np.arange(n_lon)
    jn = (j + 1) % n_lon
    faces = [np.stack([np.full(n_lon, top), 1 + j, 1 + jn], 1),
             np.stack([np.full(n_lon, bottom), 1 + (nr - 1) * n_lon + jn, 1 + (nr - 1) * n_lon + j], 1)]
    for r in range(nr - 1):
        a, b = 1 + r * n_lon + j, 1 + r * n_lon + jn
        c, d = 1 + (r + 1) * n_lon + jn, 1 + (r + 1) * n_lon + j
        faces += [np.stack([a, d, c], 1), np.stack([a, c, b], 1)]
    return v, np.concatenate(faces).astype(np.uint32)


def capsule_mesh(radius: float, half_length: float) -> tuple[np.ndarray, np.ndarray]:
    """A capsule along z (MuJoCo's convention: size = (radius, half length of the cylinder))."""
    return uv_sphere(radius, z_offset_top=half_length, z_offset_bottom=-half_length)


def quad_mesh(half_x: float, half_y: float, z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[-half_x, -half_y, z], [half_x, -half_y, z], [half_x, half_y, z], [-half_x, half_y, z]], np.float32)
    return v, np.array([[0, 1, 2], [0, 2, 3]], np.uint32)


# ----------------------------------------------------------------------------- rotations

def mat_to_wxyz(mats: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) → unit quaternions (..., 4) w, x, y, z (w ≥ 0)."""
    m = np.asarray(mats, np.float64)
    shape = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    t = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    q = np.empty((m.shape[0], 4))
    # four branches, pick the numerically best per matrix
    cand = np.stack([t, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    for branch in range(4):
        sel = k == branch
        if not np.any(sel):
            continue
        a = m[sel]
        if branch == 0:
            s = np.sqrt(1.0 + t[sel]) * 2
            q[sel] = np.stack([0.25 * s, (a[:, 2, 1] - a[:, 1, 2]) / s, (a[:, 0, 2] - a[:, 2, 0]) / s,
                               (a[:, 1, 0] - a[:, 0, 1]) / s], 1)
        elif branch == 1:
            s = np.sqrt(1.0 + a[:, 0, 0] - a[:, 1, 1] - a[:, 2, 2]) * 2
            q[sel] = np.stack([(a[:, 2, 1] - a[:, 1, 2]) / s, 0.25 * s, (a[:, 0, 1] + a[:, 1, 0]) / s,
                               (a[:, 0, 2] + a[:, 2, 0]) / s], 1)
        elif branch == 2:
            s = np.sqrt(1.0 + a[:, 1, 1] - a[:, 0, 0] - a[:, 2, 2]) * 2
            q[sel] = np.stack([(a[:, 0, 2] - a[:, 2, 0]) / s, (a[:, 0, 1] + a[:, 1, 0]) / s, 0.25 * s,
                               (a[:, 1, 2] + a[:, 2, 1]) / s], 1)
        else:
            s = np.sqrt(1.0 + a[:, 2, 2] - a[:, 0, 0] - a[:, 1, 1]) * 2
            q[sel] = np.stack([(a[:, 1, 0] - a[:, 0, 1]) / s, (a[:, 0, 2] + a[:, 2, 0]) / s,
                               (a[:, 1, 2] + a[:, 2, 1]) / s, 0.25 * s], 1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(*shape, 4)


def yaw_of_wxyz(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


# MuJoCo cameras look along −z with y up; viser frustums follow OpenCV (+z forward, y down).
MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


# ----------------------------------------------------------------------------- robot

@dataclass
class RobotGeom:
    name: str  # scene-node-safe name
    geom_id: int
    vertices: np.ndarray
    faces: np.ndarray
    color: tuple[int, int, int]
    kind: int = mujoco.mjtGeom.mjGEOM_SPHERE
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)


def robot_geoms(model: mujoco.MjModel, group: int = C.ROBOT_GEOM_GROUP) -> list[RobotGeom]:
    """Meshes of the model's robot geoms (group `group`), each in its own geom frame."""
    out = []
    for g in range(model.ngeom):
        if int(model.geom_group[g]) != group:
            continue
        kind, size = int(model.geom_type[g]), model.geom_size[g]
        if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            v, f = uv_sphere(float(size[0]))
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            v, f = capsule_mesh(float(size[0]), float(size[1]))
        elif kind == mujoco.mjtGeom.mjGEOM_BOX:
            v, f = box_mesh(size[:3])
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            v, f = capsule_mesh(float(size[0]), float(size[1]))  # close enough for a viewer
        else:
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
        if not name:
            body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[g])) or "body"
            name = f"{body}_g{g}"
        rgba = model.geom_rgba[g]
        color = tuple(int(round(255 * float(c))) for c in rgba[:3])
        out.append(RobotGeom(name, g, v, f, color, kind, tuple(float(x) for x in size[:3])))  # type: ignore[arg-type]
    return out


UNIT_MESHES = {  # unit primitives the batches scale per instance
    "sphere": uv_sphere(1.0, n_lat=10, n_lon=14),
    "box": box_mesh([1.0, 1.0, 1.0]),
    # an open cylinder of radius 1 from z = −1 to 1 (the capsule's end spheres close it)
    "cylinder": None,
}


def _unit_cylinder(n: int = 14) -> tuple[np.ndarray, np.ndarray]:
    a = 2 * np.pi * np.arange(n) / n
    ring = np.stack([np.cos(a), np.sin(a)], 1)
    v = np.concatenate([np.c_[ring, -np.ones(n)], np.c_[ring, np.ones(n)]]).astype(np.float32)
    j, jn = np.arange(n), (np.arange(n) + 1) % n
    f = np.concatenate([np.stack([j, jn, n + jn], 1), np.stack([j, n + jn, n + j], 1)]).astype(np.uint32)
    return v, f


UNIT_MESHES["cylinder"] = _unit_cylinder()


@dataclass
class PrimitiveBatch:
    """Every robot part of one primitive kind, as instances of a unit mesh (one batched scene node).

    Instance m follows robot geom `geom_index[m]`, shifted `offset_z[m]` along the geom's z axis (the
    end spheres of a capsule) and scaled by `scale[m]` (radius, or box half sizes, or (r, r, half
    length) for a capsule's cylinder)."""

    kind: str
    vertices: np.ndarray
    faces: np.ndarray
    geom_index: np.ndarray  # (M,) into the robot_geoms list
    offset_z: np.ndarray  # (M,)
    scale: np.ndarray  # (M, 3)
    color: np.ndarray  # (M, 3) uint8

    @property
    def node(self) -> str:
        return {"sphere": "spheres", "box": "boxes", "cylinder": "cylinders"}[self.kind]

    def place(self, poses: RobotPoses, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (n·M, 3) and orientations (n·M, 4), env-major, of every instance for n envs."""
        pos = poses.geom_pos[:, self.geom_index]  # (n, M, 3)
        if np.any(self.offset_z):
            axis = poses.geom_mat[:, self.geom_index][..., 2]  # (n, M, 3): the geoms' z axes
            pos = pos + axis * self.offset_z[None, :, None]
        pos = pos + np.asarray(offset, np.float64).reshape(-1, 1, 3)
        wxyz = poses.geom_wxyz[:, self.geom_index]
        return pos.reshape(-1, 3).astype(np.float32), wxyz.reshape(-1, 4).astype(np.float32)


def robot_primitives(geoms: list[RobotGeom]) -> list[PrimitiveBatch]:
    """Group the robot geoms into at most three batches (spheres, boxes, cylinders): a capsule is a
    cylinder and two spheres. Three scene nodes for any number of robots keeps updates cheap."""
    parts: dict[str, list[tuple[int, float, tuple[float, float, float], tuple[int, int, int]]]] = {
        "sphere": [], "box": [], "cylinder": []}
    for k, g in enumerate(geoms):
        r, hl = g.size[0], g.size[1]
        if g.kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            parts["sphere"].append((k, 0.0, (r, r, r), g.color))
        elif g.kind == mujoco.mjtGeom.mjGEOM_BOX:
            parts["box"].append((k, 0.0, g.size, g.color))
        elif g.kind in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
            parts["cylinder"].append((k, 0.0, (r, r, hl), g.color))
            if g.kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
                parts["sphere"].append((k, hl, (r, r, r), g.color))
                parts["sphere"].append((k, -hl, (r, r, r), g.color))
    out = []
    for kind, rows in parts.items():
        if not rows:
            continue
        v, f = UNIT_MESHES[kind]
        out.append(PrimitiveBatch(kind, v, f, np.array([r[0] for r in rows], np.int64),
                                  np.array([r[1] for r in rows], np.float64),
                                  np.array([r[2] for r in rows], np.float32),
                                  np.array([r[3] for r in rows], np.uint8)))
    return out


@dataclass
class RobotPoses:
    geom_pos: np.ndarray  # (n, G, 3) world (sim frame) positions
    geom_wxyz: np.ndarray  # (n, G, 4)
    geom_mat: np.ndarray  # (n, G, 3, 3)
    camera_pos: np.ndarray | None  # (n, 3)
    camera_wxyz: np.ndarray | None  # (n, 4), OpenCV convention (+z forward, y down)


class RobotPoser:
    """Geom and depth-camera poses from streamed qpos: mj_kinematics on one local MjData per env."""

    def __init__(self, model: mujoco.MjModel, geoms: list[RobotGeom], camera: str = C.DEPTH_CAMERA,
                 max_envs: int = 1024):
        self.model = model
        self.geom_ids = np.array([g.geom_id for g in geoms], dtype=np.int64)
        self.camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        self.max_envs = max_envs
        self._datas: list[mujoco.MjData] = []

    @property
    def nq(self) -> int:
        return int(self.model.nq)

    def poses(self, qpos: np.ndarray) -> RobotPoses:
        qpos = np.asarray(qpos, np.float64)
        n = min(qpos.shape[0], self.max_envs)
        nq = min(qpos.shape[1], self.model.nq)
        while len(self._datas) < n:
            self._datas.append(mujoco.MjData(self.model))
        gpos = np.empty((n, self.geom_ids.size, 3))
        gmat = np.empty((n, self.geom_ids.size, 3, 3))
        cpos = np.empty((n, 3)) if self.camera_id >= 0 else None
        cmat = np.empty((n, 3, 3)) if self.camera_id >= 0 else None
        for i in range(n):
            d = self._datas[i]
            q = qpos[i, :nq]
            if not np.all(np.isfinite(q)):
                q = np.nan_to_num(q)
            d.qpos[:nq] = q
            mujoco.mj_kinematics(self.model, d)
            gpos[i] = d.geom_xpos[self.geom_ids]
            gmat[i] = d.geom_xmat[self.geom_ids].reshape(-1, 3, 3)
            if cpos is not None:
                mujoco.mj_camlight(self.model, d)
                cpos[i] = d.cam_xpos[self.camera_id]
                cmat[i] = d.cam_xmat[self.camera_id].reshape(3, 3)
        cam_wxyz = mat_to_wxyz(cmat @ MJ_TO_CV) if cmat is not None else None
        return RobotPoses(gpos, mat_to_wxyz(gmat), gmat, cpos, cam_wxyz)


# ----------------------------------------------------------------------------- terrain

KIND_COLORS = {  # (easy, hard) RGB per terrain type; levels interpolate
    "plane": ((176, 190, 170), (150, 166, 142)),
    "pyramid_stairs": ((150, 182, 214), (62, 110, 170)),
    "inverted_stairs": ((196, 170, 218), (112, 74, 156)),
    "boxes": ((232, 196, 150), (190, 120, 52)),
    "gaps": ((226, 160, 160), (168, 64, 64)),
}
DEFAULT_KIND_COLOR = ((200, 200, 200), (120, 120, 120))


def tile_color(kind: str, level: int, rows: int) -> tuple[int, int, int]:
    easy, hard = KIND_COLORS.get(kind, DEFAULT_KIND_COLOR)
    t = level / max(rows - 1, 1)
    return tuple(int(round(a + (b - a) * t)) for a, b in zip(easy, hard))  # type: ignore[return-value]


def colormap(name: str) -> np.ndarray:
    """A matplotlib colour map as a (256, 3) uint8 lookup table (a grey ramp without matplotlib)."""
    try:
        import matplotlib

        cmap = matplotlib.colormaps[name]
        return (np.asarray(cmap(np.linspace(0, 1, 256)))[:, :3] * 255).astype(np.uint8)
    except Exception:  # noqa: BLE001 - a grey ramp when matplotlib is missing
        ramp = np.linspace(0, 255, 256).astype(np.uint8)
        return np.stack([ramp] * 3, axis=1)


def height_colour_index(height: np.ndarray, reference: np.ndarray, min_span: float = 0.4) -> np.ndarray:
    """Terrain heights → [0, 1] for a colour map: the reference's median at 0.5 (flat ground is mid
    colour), a span of at least `min_span` metres."""
    ref = np.asarray(reference, np.float64)
    mid = float(np.median(ref))
    span = max(float(np.ptp(ref)), min_span)
    return np.clip(0.5 + (np.asarray(height, np.float64) - mid) / span, 0.0, 1.0)


def _quads(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quads (Q, 4, 3), corners counter-clockwise seen from the front → (vertices, faces)."""
    q = corners.shape[0]
    v = corners.reshape(-1, 3).astype(np.float32)
    base = (4 * np.arange(q, dtype=np.uint32))[:, None]
    f = np.concatenate([base + np.array([0, 1, 2], np.uint32), base + np.array([0, 2, 3], np.uint32)], axis=1)
    return v, f.reshape(-1, 3)


def _merge_runs(keys: list[np.ndarray], position: np.ndarray) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Items with equal keys at consecutive integer positions merge into runs: returns the keys of
    each run, its first and its last position."""
    keys = [np.asarray(k) for k in keys]
    position = np.asarray(position, np.int64)
    order = np.lexsort([position, *keys[::-1]])
    ks = [k[order] for k in keys]
    p = position[order]
    new = np.ones(p.size, dtype=bool)
    if p.size > 1:
        same = np.logical_and.reduce([k[1:] == k[:-1] for k in ks])
        new[1:] = ~(same & (p[1:] == p[:-1] + 1))
    first = np.flatnonzero(new)
    last = np.r_[first[1:] - 1, p.size - 1]
    return [k[first] for k in ks], p[first], p[last]


def heightfield_mesh(box_pos: np.ndarray, box_size: np.ndarray, half: float,
                     min_height: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """The visible surface of a tile's boxes (axis-aligned, standing on the floor z = 0) as one mesh:
    the tile square is cut along every box edge, each cell gets the highest box top over it, and the
    mesh holds the cells' tops above the floor and the vertical faces where neighbouring heights
    differ (down to the floor at the tile border). Nothing is drawn twice (no nested or buried box
    faces), which keeps a software rasteriser fast; all faces point outward (front side)."""
    if not np.any(np.asarray(box_size, np.float64).reshape(-1, 3)[:, 2] > 0):
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32)
    xs, ys, h = height_cells(box_pos, box_size, clip=half, decimals=6)
    h = np.where(h > min_height, h, 0.0)
    quads = []
    # tops, facing +z: per x-column, runs of cells of equal height along y; then equal runs of
    # neighbouring columns merge into one rectangle (greedy meshing)
    ny = h.shape[1]
    start = np.ones_like(h, dtype=bool)
    start[:, 1:] = h[:, 1:] != h[:, :-1]
    i, j0 = np.nonzero(start & (h > 0))
    if i.size:
        run_id = np.cumsum(start.ravel()).reshape(h.shape) - 1  # run index of every cell
        last = np.zeros(run_id.max() + 1, np.int64)
        jj = np.broadcast_to(np.arange(ny), h.shape)
        np.maximum.at(last, run_id.ravel(), jj.ravel())
        j1 = last[run_id[i, j0]]
        (j0, j1, z), i0, i1 = _merge_runs([j0, j1, h[i, j0]], i)
        x0, x1, y0, y1 = xs[i0], xs[i1 + 1], ys[j0], ys[j1 + 1]
        quads.append(np.stack([np.stack([x0, y0, z], -1), np.stack([x1, y0, z], -1),
                               np.stack([x1, y1, z], -1), np.stack([x0, y1, z], -1)], 1))
    # vertical faces where neighbouring cells differ, with the floor outside the tile; a run of cells
    # along the line with the same two heights is one face. Worked out for lines u = const (u = x, v = y),
    # then for y-lines on the transposed grid with u and v swapped back.
    for hu, us, vs, swap in ((h, xs, ys, False), (h.T, ys, xs, True)):
        hp = np.pad(hu, ((1, 1), (0, 0)))
        a, b = hp[:-1], hp[1:]  # height on the −u side and on the +u side of u-line k
        k, j = np.nonzero(a != b)
        if not k.size:
            continue
        (k, ha, hb), j0, j1 = _merge_runs([k, a[k, j], b[k, j]], j)
        u, v0, v1 = us[k.astype(np.int64)], vs[j0], vs[j1 + 1]
        lo, hi = np.minimum(ha, hb), np.maximum(ha, hb)
        c = np.stack([np.stack([u, v0, lo], -1), np.stack([u, v1, lo], -1),
                      np.stack([u, v1, hi], -1), np.stack([u, v0, hi], -1)], 1)  # this order faces +u
        faces_minus = ha < hb  # the high side is +u: the face looks toward −u
        if swap:  # (v, u, z) is a reflection of (u, v, z): it turns every face around
            c, faces_minus = c[:, :, [1, 0, 2]], ~faces_minus
        c[faces_minus] = c[faces_minus][:, ::-1]
        quads.append(c)
    if not quads:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32)
    return _quads(np.concatenate(quads))


@dataclass
class TileMesh:
    row: int
    col: int
    kind: str
    level: int
    origin: tuple[float, float]
    vertices: np.ndarray  # tile frame
    faces: np.ndarray
    color: tuple[int, int, int]


def terrain_tiles(description: dict) -> list[TileMesh]:
    """One mesh per tile from a TerrainGrid description: the visible surface of its boxes
    (heightfield_mesh), in the tile frame; tiles without boxes (plane) are skipped."""
    rows = int(description.get("rows", 1))
    half = float(description.get("tile_size", 8.0)) / 2
    out = []
    for t in description.get("tiles", []):
        pos = np.asarray(t.get("box_pos", np.zeros((0, 3))), np.float32).reshape(-1, 3)
        size = np.asarray(t.get("box_size", np.zeros((0, 3))), np.float32).reshape(-1, 3)
        keep = np.all(size > 0, axis=1)
        pos, size = pos[keep], size[keep]
        if pos.shape[0] == 0:
            continue
        v, f = heightfield_mesh(pos, size, half)
        if f.shape[0] == 0:
            continue
        kind, level = str(t.get("kind", "?")), int(t.get("level", t.get("row", 0)))
        origin = tuple(float(x) for x in t.get("origin", (0.0, 0.0)))[:2]
        out.append(TileMesh(int(t.get("row", 0)), int(t.get("col", 0)), kind, level, origin, v, f,
                            tile_color(kind, level, rows)))
    return out


def floor_instances(description: dict) -> tuple[np.ndarray, np.ndarray]:
    """Positions (T, 3) and colours (T, 3) of one floor quad per tile (a checker of kind colours)."""
    rows = int(description.get("rows", 1))
    pos, col = [], []
    for t in description.get("tiles", []):
        o = t.get("origin", (0.0, 0.0))
        pos.append([float(o[0]), float(o[1]), -0.002])
        c = np.array(tile_color(str(t.get("kind", "?")), int(t.get("level", 0)), rows), float)
        shade = 0.80 if (int(t.get("row", 0)) + int(t.get("col", 0))) % 2 else 0.88
        col.append(np.clip(c * shade + 255 * (1 - shade) * 0.35, 0, 255))
    return np.asarray(pos, np.float32).reshape(-1, 3), np.asarray(col, np.uint8).reshape(-1, 3)


def tile_origin(description: dict, tiles: np.ndarray) -> np.ndarray:
    """Grid origins (n, 2) of tiles (n, 2) (row, col): x = row · tile_size, y = col · tile_size."""
    size = float(description.get("tile_size", 8.0)) if description else 8.0
    return np.asarray(tiles, np.float64).reshape(-1, 2) * size
