"""Tree tiles: a forest's far trees as a few meshes, for the frames of a culled world.

A camera over a wide area sees a thousand trees or more. Drawn one by one, each is a
draw call (about 20 us on this machine's CPU GL, box or not), and a cylinder at
MuJoCo's default quality about 900 triangles (about 100 us), so a frame would cost
more the more trees are in view. The render model of a culled world therefore holds
the forest cut into square tiles (``VideoConfig.tile_m`` on a side), each tile's trees
twice, in two mesh assets (no geoms: the physics never sees them): as boxes of their
size (12 triangles a tree) and as octagonal prisms (22). A camera draws a tile as one
mesh when even the widest tree in it spans fewer pixels at the tile's nearest point
than ``VideoConfig.box_below_px`` (the boxes: where a single tree would be drawn as a
box anyway) or ``VideoConfig.prism_below_px`` (the prisms, whose facets are then under
a pixel); nearer trees are drawn one by one
(:func:`~apfsa_mj.sim.rendering.draw_obstacles`).

The tiles live in a copy of the flight's spec, compiled for rendering only
(:func:`tiled_render_model`): the same bodies, joints, mocap bodies, geoms and cameras
in the same order, so a log's ``qpos`` and the movers' positions apply to it as they
are; the simulation's own model is left as it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apfsa_mj.scene import Scene
from apfsa_mj.sim._mujoco import mujoco

__all__ = ["SHAPES", "TreeTiles", "tile_levels", "tiled_render_model", "tree_tiles"]

# The shapes a tile draws its trees as, each of radius 1 and height 1 standing on z = 0:
# a box (its corners and faces), and an octagonal prism, its top closed.
_CORNERS = np.array(
    [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0],
     [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
    dtype=float,
)
_FACES = np.array(
    [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
     [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]],
    dtype=np.int64,
)
_SIDES = 8
_ANGLES = 2.0 * np.pi * np.arange(_SIDES) / _SIDES
_RING = np.column_stack([np.cos(_ANGLES), np.sin(_ANGLES), np.zeros(_SIDES)])
_PRISM = np.vstack([_RING, _RING + np.array([0.0, 0.0, 1.0])])  # bottom ring, then top
_PRISM_FACES = np.array(
    [face for i in range(_SIDES)
     for face in ([i, (i + 1) % _SIDES, _SIDES + (i + 1) % _SIDES],
                  [i, _SIDES + (i + 1) % _SIDES, _SIDES + i])]
    + [[_SIDES, _SIDES + i, _SIDES + i + 1] for i in range(1, _SIDES - 1)],
    dtype=np.int64,
)
SHAPES = ("box", "prism")
"""The levels of a tile, coarsest first: its trees as boxes, or as octagonal prisms."""
_SHAPE_MESHES = {"box": (_CORNERS, _FACES), "prism": (_PRISM, _PRISM_FACES)}
_MESH_PREFIX = "tree_tile_"


@dataclass(frozen=True)
class TreeTiles:
    """The tiles of a render model (``T`` tiles of ``N`` trees, ``S`` shapes: :data:`SHAPES`).

    Attributes:
        mesh_ids: Each tile's mesh of each shape in the render model, ``(T, S)``.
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
    spec: mujoco.MjSpec, scene: Scene, tile_m: float
) -> tuple[mujoco.MjModel, TreeTiles]:
    """A copy of ``spec`` with ``scene``'s trees as tile meshes, compiled; and its tiles.

    Each tree is a box of half-width ``r`` and an octagonal prism of radius ``r`` (its
    corners on the trunk's circle), both of height ``h`` (its cylinder's top); a tile's
    trees make one mesh asset of each shape. ``spec`` itself is not changed.
    """
    copy = spec.copy()
    tile_of_tree, members = tree_tiles(scene, tile_m)
    xy = scene.cylinder_centers
    radius, height = scene.cylinder_radii, scene.cylinder_heights
    count = len(members)
    centers = np.zeros((count, 3))
    bounds = np.zeros(count)
    widest = np.zeros(count)
    for k, trees in enumerate(members):
        scale = np.stack([radius[trees], radius[trees], height[trees]], axis=1)
        base = np.column_stack([xy[trees], np.zeros(len(trees))])
        for shape in SHAPES:
            unit, unit_faces = _SHAPE_MESHES[shape]
            vertices = (unit[None, :, :] * scale[:, None, :] + base[:, None, :]).reshape(-1, 3)
            faces = unit_faces[None, :, :] + len(unit) * np.arange(len(trees))[:, None, None]
            mesh = copy.add_mesh(name=f"{_MESH_PREFIX}{shape}_{k}")
            mesh.uservert = vertices.ravel().tolist()
            mesh.userface = faces.reshape(-1).tolist()
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
            if shape == "box":  # the largest: its bounds hold the prisms too
                low, high = vertices.min(axis=0), vertices.max(axis=0)
                centers[k] = 0.5 * (low + high)
                bounds[k] = 0.5 * float(np.linalg.norm(high - low))
        widest[k] = float(radius[trees].max())
    model = copy.compile()
    ids = np.array(
        [[model.mesh(f"{_MESH_PREFIX}{shape}_{k}").id for shape in SHAPES] for k in range(count)],
        dtype=np.int64,
    ).reshape(count, len(SHAPES))
    rotations = np.zeros((count, len(SHAPES), 9))
    for (k, level), mesh_id in np.ndenumerate(ids):
        mujoco.mju_quat2Mat(rotations[k, level], model.mesh_quat[mesh_id])
    tiles = TreeTiles(
        mesh_ids=ids,
        positions=model.mesh_pos[ids].copy() if count else np.zeros((0, len(SHAPES), 3)),
        rotations=rotations,
        centers=centers,
        bounds=bounds,
        widest=widest,
        tile_of_tree=tile_of_tree,
    )
    return model, tiles


def tile_levels(
    tiles: TreeTiles, eye: np.ndarray, pixels_per_m: float, below_px: tuple[float, ...]
) -> np.ndarray:
    """The shape each tile is drawn as from ``eye`` [m], ``(T,)``.

    An index into :data:`SHAPES`, or -1 for a tile whose trees are drawn one by one.
    With ``p = 2 r_max pixels_per_m / d``, the pixels its widest tree spans at the
    tile's nearest possible point (at ``d = |c - eye| - R`` of its bounding sphere), a
    tile takes the first shape ``s`` with ``p < below_px[s]`` (0 turns a shape off).
    """
    near = np.maximum(np.linalg.norm(tiles.centers - eye, axis=1) - tiles.bounds, 0.0)
    span = 2.0 * tiles.widest * pixels_per_m  # pixels x metres
    levels = np.full(len(tiles.widest), -1, dtype=np.int64)
    for level in range(len(below_px) - 1, -1, -1):  # the coarsest that fits wins
        levels[span < below_px[level] * near] = level
    return levels
