"""Writes grove.ply: a small mesh map for `yopo sim --world-file`, built and written by trimesh.

The geometry is trimesh's own primitives (cylinders, boxes, icospheres) placed from a fixed
numpy seed; the PLY bytes are trimesh's binary little-endian exporter, so the simulator's PLY
reader is exercised on a file written by a tool outside this project. Frame: z up, metres;
the protocol's start (0, 0, 2), goal (20, 0, 2) and switching goal (10, 15, 2) stay clear.

    python3 -m venv venv && venv/bin/pip install trimesh==5.2.5 numpy
    venv/bin/python tests/data/maps/make_grove.py tests/data/maps/grove.ply
"""

import sys

import numpy as np
import trimesh

KEEP_CLEAR = [(0.0, 0.0, 2.0), (20.0, 0.0, 2.0), (10.0, 15.0, 2.0)]
CLEARANCE = 2.5


def clear(center, reach):
    c = np.asarray(center, dtype=float)
    return all(np.linalg.norm(c[:2] - np.asarray(p[:2])) > CLEARANCE + reach for p in KEEP_CLEAR)


def main(out):
    rng = np.random.default_rng(20261217)
    parts = []
    # Trunks: 4-7 m cylinders, radius 0.2-0.45 m.
    placed = []
    while len(placed) < 34:
        x, y = rng.uniform(3.0, 26.0), rng.uniform(-9.0, 17.0)
        r = rng.uniform(0.2, 0.45)
        if not clear((x, y), r) or any(np.hypot(x - a, y - b) < 2.2 for a, b in placed):
            continue
        placed.append((x, y))
        h = rng.uniform(4.0, 7.0)
        trunk = trimesh.creation.cylinder(radius=r, height=h, sections=20)
        trunk.apply_translation((x, y, h / 2.0))
        parts.append(trunk)
    # Two low walls across the way, each with a gap.
    for x, gap_y in [(8.0, -2.5), (15.5, 3.0)]:
        for y0, y1 in [(-9.0, gap_y - 1.2), (gap_y + 1.2, 9.0)]:
            if not clear((x, 0.5 * (y0 + y1)), 0.0) and y1 - y0 < 1.0:
                continue
            wall = trimesh.creation.box(extents=(0.3, y1 - y0, 3.0))
            wall.apply_translation((x, 0.5 * (y0 + y1), 1.5))
            parts.append(wall)
    # Boulders.
    for _ in range(8):
        x, y = rng.uniform(3.0, 26.0), rng.uniform(-9.0, 17.0)
        r = rng.uniform(0.5, 1.1)
        if clear((x, y), r):
            ball = trimesh.creation.icosphere(subdivisions=2, radius=r)
            ball.apply_translation((x, y, r * 0.6))
            parts.append(ball)
    grove = trimesh.util.concatenate(parts)
    grove.export(out, file_type="ply", encoding="binary")
    print(f"{out}: {len(grove.vertices)} vertices, {len(grove.faces)} faces, {len(parts)} parts")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "grove.ply")
