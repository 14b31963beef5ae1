#!/usr/bin/python3
"""OpenVDB fixtures for tests/vdb.rs, made at test time by OpenVDB itself (Debian's
python3-openvdb). Run with /usr/bin/python3.

  vdb_fixtures.py sphere OUTDIR     OUTDIR/sphere.vdb (blosc, OpenVDB's default):
      'density'  FloatGrid, fog volume: a sphere of radius 20 voxels whose density ramps
                 linearly from 1 at the centre to 0 at the surface, centred at index
                 (-17, 25, 120); plus active tiles: a 16^3 box of 0.75 (eight leaf-sized
                 tiles) and a 128^3 box of 0.125 (one internal-node tile). Voxel size 0.05,
                 translated by (0.3, -0.2, 0.1).
      'velocity' Vec3SGrid on the same sphere (value = (x, y, z) offset / 20) with a
                 rotated, non-uniformly scaled affine transform.
  vdb_fixtures.py dump FILE OUT.json  every active value (voxels and tiles) of every grid,
      with OpenVDB's own world positions of each item's min and max index corners.
"""
import json, os, sys
import numpy as np
import pyopenvdb as vdb

R = 20


def sphere(outdir):
    c = np.arange(2 * R + 1) - R
    x, y, z = np.meshgrid(c, c, c, indexing='ij')  # pyopenvdb arrays are [i, j, k] = (x, y, z)
    r = np.sqrt(x * x + y * y + z * z)
    inside = r < R
    dens = np.where(inside, 1.0 - r / R, 0.0).astype(np.float32)
    g = vdb.FloatGrid()
    g.copyFromArray(dens, ijk=(-17 - R, 25 - R, 120 - R), tolerance=0.0)
    g.fill((64, 0, 0), (79, 15, 15), 0.75, active=True)
    g.fill((128, 128, 128), (255, 255, 255), 0.125, active=True)
    g.name = 'density'
    g.gridClass = vdb.GridClass.FOG_VOLUME
    xf = vdb.createLinearTransform(voxelSize=0.05)
    xf.translate((0.3, -0.2, 0.1))
    g.transform = xf

    vel = np.zeros(dens.shape + (3,), dtype=np.float32)
    for a, comp in enumerate((x, y, z)):
        vel[..., a] = np.where(inside, comp / R, 0.0)
    v = vdb.Vec3SGrid()
    v.copyFromArray(vel, ijk=(-R, -R, -R), tolerance=(0.0, 0.0, 0.0))
    v.name = 'velocity'
    cs, sn = np.cos(0.5), np.sin(0.5)
    v.transform = vdb.createLinearTransform(
        [[0.1 * cs, 0.1 * sn, 0, 0], [-0.2 * sn, 0.2 * cs, 0, 0], [0, 0, 0.05, 0], [1, 2, 3, 1]])
    os.makedirs(outdir, exist_ok=True)
    vdb.write(os.path.join(outdir, 'sphere.vdb'), grids=[g, v])


def dump(path, out):
    grids, _ = vdb.readAll(path)
    res = {}
    for g in grids:
        items = []
        for it in g.citerOnValues():
            lo, hi, val = it['min'], it['max'], it['value']
            val = list(val) if isinstance(val, tuple) else [val]
            items.append({'min': list(lo), 'max': list(hi), 'value': val,
                          'ws_min': list(g.transform.indexToWorld(lo)),
                          'ws_max': list(g.transform.indexToWorld(hi))})
        res[g.name] = {'items': items, 'active_voxels': g.activeVoxelCount(),
                       'background': g.background if not isinstance(g.background, tuple) else list(g.background)}
    with open(out, 'w') as f:
        json.dump(res, f)


if __name__ == '__main__':
    {'sphere': lambda: sphere(sys.argv[2]), 'dump': lambda: dump(sys.argv[2], sys.argv[3])}[sys.argv[1]]()
