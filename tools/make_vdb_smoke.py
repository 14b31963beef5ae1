#!/usr/bin/python3
"""Writes the .vdb that graphs/vdb_smoke.json renders: a noisy (pyroclastic) sphere of
radius 1 at the origin, 96^3 voxels, as an OpenVDB FloatGrid 'density' (fog volume, blosc
compression; the constant core is pruned to tiles). Needs Debian's python3-openvdb and
python3-numpy (run with /usr/bin/python3). Usage: make_vdb_smoke.py OUT.vdb"""
import os, sys
import numpy as np
import pyopenvdb as vdb

out = sys.argv[1]
N, extent = 96, 1.3
c = (np.arange(N) + 0.5) / N * 2 * extent - extent  # voxel centres in world space
x, y, z = np.meshgrid(c, c, c, indexing='ij')
r = np.sqrt(x * x + y * y + z * z)
rng = np.random.default_rng(3)
noise = np.zeros_like(r)
amp, freq = 1.0, 1.5
for _ in range(4):  # cheap fBm: random-phase sine sums
    for _ in range(3):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        noise += amp * np.sin(2 * np.pi * freq * (d[0] * x + d[1] * y + d[2] * z) + rng.uniform(0, 2 * np.pi))
    amp, freq = amp * 0.5, freq * 2.0
density = np.clip((0.85 + 0.15 * noise / 3.0 - r) / 0.1, 0.0, 1.0).astype(np.float32)

g = vdb.FloatGrid()
g.copyFromArray(density, ijk=(0, 0, 0), tolerance=0.0)
g.prune()
g.name = 'density'
g.gridClass = vdb.GridClass.FOG_VOLUME
xf = vdb.createLinearTransform(voxelSize=2 * extent / N)
xf.translate((-extent + extent / N,) * 3)  # index ijk is the voxel centre
g.transform = xf
os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
vdb.write(out, grids=[g])
print(out, 'active voxels', g.activeVoxelCount(), 'leaves', g.leafCount())
