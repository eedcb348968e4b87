"""Load the compiled perception kernels before a run (numba, ``cache=True``): the LiDAR ray
casting, the per-object geometry, the payload intensity, the rotated-box intersection, NMS and
the AP matching, the cell regions and counts. A
run's CPU time then holds no compilation or cache load, and the first cycle costs what the
others do."""

from __future__ import annotations

import numpy as np

from ..config import PerceptionConfig
from . import box_kernels, detector, grid, payload, shape
from .lidar import random_urban_boxes, scan, scan_many, visible_ids


def warm_up(cfg: PerceptionConfig) -> None:
    """Call every perception kernel once on a tiny input (one LiDAR frame among three
    vehicles, two boxes)."""
    box_kernels.warm_up()
    shape.warm_up()
    detector.warm_up(cfg)
    grid.warm_up()
    payload.intensity(np.zeros((1, 3)), np.zeros((1, 2)), cfg.lidar_height_m)
    payload.raw_records(np.zeros((1, 3)), np.zeros((1, 2)), cfg.lidar_height_m)
    rng = np.random.default_rng(0)
    boxes = random_urban_boxes(3, rng)
    frame = scan(0, boxes, None, cfg, rng)
    frame.density()
    visible_ids(scan_many([0, 1], boxes, None, cfg, rng))
