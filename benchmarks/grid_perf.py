"""Build time and memory of the clearance grid (eq. 2) on the paper's 200 x 200 x 20 m scenes.

Usage::

    python benchmarks/grid_perf.py [--repeats 5]

Prints, per scene and cell size ``dl``: ``N_x x N_y x N_z`` (the cells of
:meth:`~apfsa_mj.geometry.grid.GridLayout.cells` over the scene's bounds), the fraction
of cells occupied by the conservative rule (centre clearance below the half-diagonal),
the median build time and the memory of the clearance array. It asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import time

from apfsa_mj.geometry.grid import GridLayout, clearance_grid
from apfsa_mj.scenarios import get_scene


def main() -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="builds per measurement")
    args = parser.parse_args()
    print(f"{'scene':26s} {'dl [m]':>6s} {'cells':>16s} {'occupied':>9s} "
          f"{'build [ms]':>10s} {'memory':>10s}")
    for name in ("forest:0", "paper-complex", "paper-local-minimum"):
        scene = get_scene(name)
        for cell in (2.0, 1.0, 0.5, 0.25):
            layout = GridLayout.cells(scene.lower, scene.upper, cell)
            cap = 0.5 * 3.0**0.5 * cell  # the half-diagonal: what the occupancy rule reads
            times = []
            for _ in range(args.repeats):
                started = time.perf_counter()
                grid = clearance_grid(scene, layout, cap)
                times.append(time.perf_counter() - started)
            shape = "x".join(str(n) for n in grid.shape)
            occupied = grid.occupied(grid.half_diagonal).mean()
            print(f"{name:26s} {cell:6.2f} {shape:>16s} {occupied:9.4f} "
                  f"{statistics.median(times) * 1e3:10.2f} "
                  f"{grid.clearance.nbytes / 2**20:8.2f} MiB")


if __name__ == "__main__":
    main()
