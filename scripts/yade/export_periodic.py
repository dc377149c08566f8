"""A periodic packing made by YADE, written with its cell for warpdem's import
(docs/periodic.md "An imported packing"); run by hand, not by CI:

    yade -x -n scripts/yade/export_periodic.py OUT.txt [RADIUS_M] [SIZE_M] [SEED]

``pack.randomPeriPack`` compresses a periodic cloud of spheres of mean radius RADIUS (30 %
fuzz) in a cube of side SIZE into a dense packing (YADE's own periodic compression); the file
gets '# cell xlo ylo zlo xhi yhi zhi xy xz yz' from ``O.cell.hSize`` (its columns the edges; YADE
keeps them orthogonal here) and one 'x y z r' line per sphere.
"""

import sys

from yade import pack
from yade.minieigenHP import Vector3

out = sys.argv[1]
radius = float(sys.argv[2]) if len(sys.argv) > 2 else 0.09e-3
size = float(sys.argv[3]) if len(sys.argv) > 3 else 2.0e-3
seed = int(sys.argv[4]) if len(sys.argv) > 4 else 1
sp = pack.randomPeriPack(radius, Vector3(size, size, size), rRelFuzz=0.3, seed=seed,
                         noPrint=True)
h = sp.cellSize
with open(out, "w") as f:
    f.write("# x y z r [m], YADE pack.randomPeriPack, radius %r, seed %d\n" % (radius, seed))
    f.write("# cell 0.0 0.0 0.0 %r %r %r 0.0 0.0 0.0\n" % (h[0], h[1], h[2]))
    for centre, r in sp:
        f.write("%r %r %r %r\n" % (centre[0], centre[1], centre[2], r))
print("wrote", out, len(sp), "spheres, cell", h)
