"""Tree tiles: a forest's far trees as a few meshes, for the frames of a culled world.

A camera over a wide area sees a thousand trees or more. Drawn one by one, each is a
draw call (about 20 us on this machine's CPU GL, box or not), and a cylinder at
MuJoCo's default quality about 900 triangles (about 100 us), so a frame would cost
more the more trees are in view. The render model of a culled world therefore holds
the forest cut into square tiles (``VideoConfig.tile_m`` on a side), each tile's trees
three times, in three mesh assets (no geoms: the physics never sees them): as boxes of
their size (10 triangles a tree: no face on the ground), as octagonal prisms (22) and
as prisms of 16 sides (46). A camera draws a tile as one mesh when even the widest tree
in it spans fewer pixels at the tile's nearest point than ``VideoConfig.box_below_px``
(the boxes: where a single tree would be drawn as a box anyway),
``VideoConfig.prism_below_px`` or ``VideoConfig.fine_prism_below_px`` (the prisms, whose
outlines are then within half a pixel of the circle's); nearer trees are drawn one by
one (:func:`~apfsa_mj.sim.rendering.draw_obstacles`). The finer shapes cost more
vertices, and vertices are what a CPU GL pays for, so each tile takes the coarsest
shape that is fine enough.

MuJoCo's compiler peaks at about 1 kB per mesh vertex (measured: 79 MB for 80,000
vertices; a tree is 8 vertices as a box, 16 and 32 as the prisms), so only the tiles a
video's cameras can reach along its flight are built (``wanted``), and only within a
memory budget: the finest shape is left out first, then the next; without room for the
boxes no tile is built (every tree is then drawn on its own, as before the tiles).

The tiles live in a copy of the flight's spec, compiled for rendering only
(:func:`tiled_render_model`): the same bodies, joints, mocap bodies, geoms and cameras
in the same order, so a log's ``qpos`` and the movers' positions apply to it as they
are; the simulation's own model is left as it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apfsa_mj.scene import Scene
from apfsa_mj.scene.capacity import available_memory
from apfsa_mj.sim._mujoco import mujoco

__all__ = [
    "BYTES_PER_MESH_VERTEX",
    "SHAPES",
    "TILE_MEMORY_SHARE",
    "TreeTiles",
    "prism_mesh",
    "tile_levels",
    "tiled_render_model",
    "tiles_near",
    "tree_tiles",
]

# The shapes a tile draws its trees as, each of radius 1 and height 1 standing on z = 0,
# without the faces on the ground (a tree stands on it: no camera sees them): a box (its
# corners and five faces), and prisms, their tops closed.
_CORNERS = np.array(
    [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0],
     [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
    dtype=float,
)
_FACES = np.array(
    [[4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
     [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]],
    dtype=np.int64,
)


def prism_mesh(sides: int) -> tuple[np.ndarray, np.ndarray]:
    """A prism of ``sides`` sides, radius 1 (its corners on the circle), height 1, top closed.

    Returns ``(vertices (2 sides, 3), faces (3 sides - 2, 3))``: the bottom ring, then
    the top ring; two triangles a side and a fan over the top. Drawn ``p`` pixels wide,
    its outline strays from the circle's by at most ``p / 2 (1 - cos(pi / sides))``
    pixels.
    """
    angles = 2.0 * np.pi * np.arange(sides) / sides
    ring = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(sides)])
    vertices = np.vstack([ring, ring + np.array([0.0, 0.0, 1.0])])
    faces = [face for i in range(sides)
             for face in ([i, (i + 1) % sides, sides + (i + 1) % sides],
                          [i, sides + (i + 1) % sides, sides + i])]
    faces += [[sides, sides + i, sides + i + 1] for i in range(1, sides - 1)]
    return vertices, np.array(faces, dtype=np.int64)


SHAPES = ("box", "prism", "fine_prism")
"""The levels of a tile, coarsest first: its trees as boxes, as octagonal prisms (their
outline within 0.46 px of the circle's at 12 px, ``VideoConfig.prism_below_px``), or
as prisms of 16 sides (0.23 px at 24 px, ``VideoConfig.fine_prism_below_px``)."""
_SHAPE_MESHES = {"box": (_CORNERS, _FACES), "prism": prism_mesh(8), "fine_prism": prism_mesh(16)}
_MESH_PREFIX = "tree_tile_"
BYTES_PER_MESH_VERTEX = 1100
"""Upper estimate of MuJoCo's compiler's peak memory per mesh vertex [bytes] (measured:
79 MB for 80,000 vertices of 400 meshes, ``ru_maxrss`` of a process compiling them)."""
TILE_MEMORY_SHARE = 0.25
"""The tiles never take more than this share of the memory available when they are built
(besides the budget they are given, ``VideoConfig.tile_memory_mb``)."""


@dataclass(frozen=True)
class TreeTiles:
    """The tiles of a render model (``T`` tiles of ``N`` trees, ``S`` shapes: :data:`SHAPES`).

    Attributes:
        mesh_ids: Each tile's mesh of each shape in the render model, ``(T, S)``; -1
            for a tile or shape that was not built (never drawn whole).
        positions: Where MuJoCo put each mesh's frame (``mesh_pos``) [m], ``(T, S, 3)``;
            a geom drawing the mesh there, with ``rotations``, puts its trees where
            they stand.
        rotations: Each mesh frame's rotation matrix, row-major, ``(T, S, 9)``.
        centers: Centre of each tile's bounding sphere [m], ``(T, 3)``.
        bounds: Radius of each tile's bounding sphere [m], ``(T,)`` (all its trees in it).
        widest: The largest tree radius in each tile [m], ``(T,)``.
        tile_of_tree: The tile of each tree of the scene, ``(N,)``.
    """

    mesh_ids: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    centers: np.ndarray
    bounds: np.ndarray
    widest: np.ndarray
    tile_of_tree: np.ndarray


def tree_tiles(scene: Scene, tile_m: float) -> tuple[np.ndarray, list[np.ndarray]]:
    """The tile of each tree of ``scene`` and each tile's trees (squares ``tile_m`` [m] wide).

    Returns:
        ``(tile_of_tree, members)``: the tile index of each tree ``(N,)``, and for each
        tile (numbered in the order of their first tree) the indices of its trees.
    """
    centers = scene.cylinder_centers
    if not len(centers):
        return np.zeros(0, dtype=np.int64), []
    cells = np.floor(centers / tile_m).astype(np.int64)
    _, first, tile_of_tree = np.unique(cells, axis=0, return_index=True, return_inverse=True)
    # Number the tiles by their first tree, so the numbering follows the scene's order.
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    tile_of_tree = rank[tile_of_tree.reshape(-1)]
    order = np.argsort(tile_of_tree, kind="stable")
    splits = np.cumsum(np.bincount(tile_of_tree, minlength=len(first)))[:-1]
    return tile_of_tree, np.split(order, splits)


def tiled_render_model(
    spec: mujoco.MjSpec, scene: Scene, tile_m: float, wanted: np.ndarray | None = None,
    budget_bytes: float | None = None,
) -> tuple[mujoco.MjModel, TreeTiles] | None:
    """A copy of ``spec`` with ``scene``'s trees as tile meshes, compiled; and its tiles.

    Each tree is a box of half-width ``r`` and prisms of radius ``r`` (their corners
    on the trunk's circle), all of height ``h`` (its cylinder's top); a tile's trees
    make one mesh asset of each shape of :data:`SHAPES`. ``spec`` itself is not changed.

    Args:
        spec: The flight's spec.
        scene: Its scene.
        tile_m: Side of a tile [m].
        wanted: Which tiles to build, by :func:`tree_tiles`' numbering (None: all).
        budget_bytes: Memory the compilation may take [bytes] (None: no bound but
            ``TILE_MEMORY_SHARE`` of :func:`~apfsa_mj.scene.capacity.available_memory`,
            which also bounds a given budget), at ``BYTES_PER_MESH_VERTEX``: the shapes
            are taken coarsest first while they fit.

    Returns:
        The render model and its tiles, or None when not even the boxes fit.
    """
    tile_of_tree, members = tree_tiles(scene, tile_m)
    count = len(members)
    built = np.ones(count, dtype=bool) if wanted is None else np.asarray(wanted, dtype=bool)
    free_share = TILE_MEMORY_SHARE * available_memory()
    budget_bytes = free_share if budget_bytes is None else min(budget_bytes, free_share)
    trees_built = sum(len(members[k]) for k in np.flatnonzero(built).tolist())
    shapes: list[str] = []  # the coarsest first, while the memory lasts
    need = 0.0
    for shape in SHAPES:
        need += trees_built * len(_SHAPE_MESHES[shape][0]) * BYTES_PER_MESH_VERTEX
        if need > budget_bytes:
            break
        shapes.append(shape)
    if not shapes:
        return None
    copy = spec.copy()
    xy = scene.cylinder_centers
    radius, height = scene.cylinder_radii, scene.cylinder_heights
    centers = np.zeros((count, 3))
    bounds = np.zeros(count)
    widest = np.zeros(count)
    for k, trees in enumerate(members):
        scale = np.stack([radius[trees], radius[trees], height[trees]], axis=1)
        base = np.column_stack([xy[trees], np.zeros(len(trees))])
        corners = (_CORNERS[None, :, :] * scale[:, None, :] + base[:, None, :]).reshape(-1, 3)
        low, high = corners.min(axis=0), corners.max(axis=0)  # the boxes hold the prisms
        centers[k] = 0.5 * (low + high)
        bounds[k] = 0.5 * float(np.linalg.norm(high - low))
        widest[k] = float(radius[trees].max())
        if not built[k]:
            continue
        for shape in shapes:
            unit, unit_faces = _SHAPE_MESHES[shape]
            vertices = (unit[None, :, :] * scale[:, None, :] + base[:, None, :]).reshape(-1, 3)
            faces = unit_faces[None, :, :] + len(unit) * np.arange(len(trees))[:, None, None]
            mesh = copy.add_mesh(name=f"{_MESH_PREFIX}{shape}_{k}")
            mesh.uservert = vertices.ravel()  # arrays, not lists: no Python float per value
            mesh.userface = faces.reshape(-1).astype(np.int32)
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    model = copy.compile()
    ids = np.full((count, len(SHAPES)), -1, dtype=np.int64)
    positions = np.zeros((count, len(SHAPES), 3))
    rotations = np.zeros((count, len(SHAPES), 9))
    for k in np.flatnonzero(built).tolist():
        for level, shape in enumerate(SHAPES):
            if shape in shapes:
                mesh_id = model.mesh(f"{_MESH_PREFIX}{shape}_{k}").id
                ids[k, level] = mesh_id
                positions[k, level] = model.mesh_pos[mesh_id]
                mujoco.mju_quat2Mat(rotations[k, level], model.mesh_quat[mesh_id])
    tiles = TreeTiles(
        mesh_ids=ids,
        positions=positions,
        rotations=rotations,
        centers=centers,
        bounds=bounds,
        widest=widest,
        tile_of_tree=tile_of_tree,
    )
    return model, tiles


def tiles_near(
    scene: Scene, tile_m: float, points: np.ndarray, reach: np.ndarray
) -> np.ndarray:
    """Which tiles have a tree within ``reach[i]`` [m] of some ``points[i]`` [m], ``(T,)``.

    Horizontally; tiles by :func:`tree_tiles`' numbering: what cameras there can draw.
    """
    tile_of_tree, members = tree_tiles(scene, tile_m)
    near = np.zeros(len(members), dtype=bool)
    xy = scene.cylinder_centers
    pts = np.asarray(points, dtype=float).reshape(-1, 3)[:, :2]
    reach = np.broadcast_to(np.asarray(reach, dtype=float), (len(pts),))
    for start in range(0, len(xy), 4096):  # trees in chunks: bounded memory
        block = xy[start:start + 4096]
        gap = np.linalg.norm(block[:, None, :] - pts[None, :, :], axis=2)
        hit = (gap <= reach[None, :]).any(axis=1)
        near[np.unique(tile_of_tree[start:start + 4096][hit])] = True
    return near


def tile_levels(
    tiles: TreeTiles, eye: np.ndarray, pixels_per_m: float, below_px: tuple[float, ...]
) -> np.ndarray:
    """The shape each tile is drawn as from ``eye`` [m], ``(T,)``.

    An index into :data:`SHAPES`, or -1 for a tile whose trees are drawn one by one.
    With ``p = 2 r_max pixels_per_m / d``, the pixels its widest tree spans at the
    tile's nearest possible point (at ``d = |c - eye| - R`` of its bounding sphere), a
    tile takes the first shape ``s`` with ``p < below_px[s]`` (0 turns a shape off)
    that was built for it.
    """
    near = np.maximum(np.linalg.norm(tiles.centers - eye, axis=1) - tiles.bounds, 0.0)
    span = 2.0 * tiles.widest * pixels_per_m  # pixels x metres
    levels = np.full(len(tiles.widest), -1, dtype=np.int64)
    for level in range(len(below_px) - 1, -1, -1):  # the coarsest that fits wins
        levels[(span < below_px[level] * near) & (tiles.mesh_ids[:, level] >= 0)] = level
    return levels
