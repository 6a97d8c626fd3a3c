"""Regions of a map for the report: rooms, split where the free space narrows.

The free space is opened with a disc of ``room_radius_m`` (cells farther than that from any obstacle);
each connected part of what remains is a room, and every free cell belongs to the room it is nearest to
(so corridors and doorways are shared out between the rooms they join).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from .mapfile import OccupancyMap


def regions(occ: OccupancyMap, room_radius_m: float = 0.35) -> NDArray[np.int32]:
    """Region label (1..n) of every free cell, 0 elsewhere."""
    free = occ.free
    if not free.any():
        return np.zeros(free.shape, dtype=np.int32)
    dist = ndimage.distance_transform_edt(free) * occ.resolution_m
    cores, n = ndimage.label(dist > room_radius_m)
    if n == 0:
        lab, _ = ndimage.label(free)
        return lab.astype(np.int32)
    _, (jj, ii) = ndimage.distance_transform_edt(cores == 0, return_indices=True)
    out = cores[jj, ii].astype(np.int32)
    out[~free] = 0
    # free cells cut off from every core (a closet behind a neck) keep their own label
    lab, m = ndimage.label(free)
    for k in range(1, m + 1):
        part = lab == k
        if not (cores[part] > 0).any():
            n += 1
            out[part] = n
    return out


def region_figures(occ: OccupancyMap, reachable: NDArray[np.bool_], covered: NDArray[np.bool_]
                   ) -> list[dict[str, Any]]:
    lab = regions(occ)
    cell = occ.cell_area_m2
    out = []
    for k in range(1, int(lab.max()) + 1):
        part = lab == k
        n_free = int(part.sum())
        if n_free == 0:
            continue
        n_reach = int((part & reachable).sum())
        jj, ii = np.nonzero(part)
        cx, cy = (ii.mean() + 0.5) * occ.resolution_m, (jj.mean() + 0.5) * occ.resolution_m
        wx, wy, _ = occ.grid_to_world(cx, cy)
        out.append({
            "region": k,
            "centre_m": [round(wx, 2), round(wy, 2)],
            "free_area_m2": round(n_free * cell, 3),
            "reachable_area_m2": round(n_reach * cell, 3),
            "covered_area_m2": round(int((part & covered).sum()) * cell, 3),
            "coverage_fraction": round(int((part & covered).sum()) / n_free, 4),
            "coverage_of_reachable": None if n_reach == 0 else round(int((part & covered & reachable).sum())
                                                                     / n_reach, 4),
        })
    return out
