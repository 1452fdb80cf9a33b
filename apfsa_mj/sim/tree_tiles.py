"""Tree tiles: a forest's far trees as a few meshes, for the frames of a culled world.

A camera over a wide area sees a thousand trees or more. Drawn one by one, each is a
draw call (about 20 us on this machine's CPU GL, box or not), so a frame would cost
more the more trees are in view. The render model of a culled world therefore holds
the forest cut into square tiles (``VideoConfig.tile_m`` on a side), each tile's trees
as boxes of their size in one mesh asset (no geom: the physics never sees it). A
camera draws a tile as one mesh when even the widest tree in it spans fewer than
``VideoConfig.box_below_px`` pixels at the tile's nearest point (where a single tree
would be drawn as a box anyway); nearer trees are drawn one by one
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

__all__ = ["TreeTiles", "far_tiles", "tiled_render_model", "tree_tiles"]

# A box of half-width 1 and height 1 standing on z = 0: its corners and its faces.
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
_MESH_PREFIX = "tree_tile_"


@dataclass(frozen=True)
class TreeTiles:
    """The tiles of a render model (``T`` tiles of ``N`` trees).

    Attributes:
        mesh_ids: Each tile's mesh in the render model, ``(T,)``.
        positions: Where MuJoCo put each mesh's frame (``mesh_pos``) [m], ``(T, 3)``;
            a geom drawing the mesh there, with ``rotations``, puts its trees where
            they stand.
        rotations: Each mesh frame's rotation matrix, row-major, ``(T, 9)``.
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

    Each tree is a box of half-width ``r`` and height ``h`` (its cylinder's footprint
    and height), all of a tile's in one mesh asset. ``spec`` itself is not changed.
    """
    copy = spec.copy()
    tile_of_tree, members = tree_tiles(scene, tile_m)
    xy = scene.cylinder_centers
    radius, height = scene.cylinder_radii, scene.cylinder_heights
    centers = np.zeros((len(members), 3))
    bounds = np.zeros(len(members))
    widest = np.zeros(len(members))
    for k, trees in enumerate(members):
        scale = np.stack([radius[trees], radius[trees], height[trees]], axis=1)
        base = np.column_stack([xy[trees], np.zeros(len(trees))])
        vertices = (_CORNERS[None, :, :] * scale[:, None, :] + base[:, None, :]).reshape(-1, 3)
        faces = (_FACES[None, :, :] + 8 * np.arange(len(trees))[:, None, None]).reshape(-1)
        mesh = copy.add_mesh(name=f"{_MESH_PREFIX}{k}")
        mesh.uservert = vertices.ravel().tolist()
        mesh.userface = faces.tolist()
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        low, high = vertices.min(axis=0), vertices.max(axis=0)
        centers[k] = 0.5 * (low + high)
        bounds[k] = 0.5 * float(np.linalg.norm(high - low))
        widest[k] = float(radius[trees].max())
    model = copy.compile()
    ids = np.array([model.mesh(f"{_MESH_PREFIX}{k}").id for k in range(len(members))],
                   dtype=np.int64)
    rotations = np.zeros((len(members), 9))
    for k, mesh_id in enumerate(ids.tolist()):
        mujoco.mju_quat2Mat(rotations[k], model.mesh_quat[mesh_id])
    tiles = TreeTiles(
        mesh_ids=ids,
        positions=model.mesh_pos[ids].copy() if len(ids) else np.zeros((0, 3)),
        rotations=rotations,
        centers=centers,
        bounds=bounds,
        widest=widest,
        tile_of_tree=tile_of_tree,
    )
    return model, tiles


def far_tiles(
    tiles: TreeTiles, eye: np.ndarray, pixels_per_m: float, box_below_px: float
) -> np.ndarray:
    """Which tiles are far enough from ``eye`` [m] to be drawn as one mesh, ``(T,)`` bool.

    A tile is far when its widest tree, at the tile's nearest possible point (its
    bounding sphere's), spans fewer than ``box_below_px`` pixels:
    ``2 r_max pixels_per_m < box_below_px (|c - eye| - R)``.
    """
    near = np.linalg.norm(tiles.centers - eye, axis=1) - tiles.bounds
    far: np.ndarray = 2.0 * tiles.widest * pixels_per_m < box_below_px * np.maximum(near, 0.0)
    return far
