"""What scripts/yade/prepare.py and shear.py share: the packing file and the measurements of a
TriaxialStressController box. Imported inside YADE (``yade -x`` puts the script, not this
folder, first in sys.argv: each script adds its folder to sys.path)."""

from yade import O


def read_packing(path):
    """(lower, upper, spheres) of a packing or cloud file [m]: a first line "# box lx ly lz
    lower_x lower_y lower_z upper_x upper_y upper_z" or "# box lower_x ... upper_z", then one
    sphere per line, x y z r."""
    with open(path) as f:
        header = f.readline().split()
        assert header[:2] == ["#", "box"], "first line: # box ..."
        values = [float(v) for v in header[2:]]
        lower, upper = values[-6:-3], values[-3:]
        spheres = [[float(v) for v in line.split()[:4]] for line in f if line.strip()
                   and not line.startswith("#")]
    return lower, upper, spheres


def coordination(sphere_set):
    """Sphere-sphere coordination 2 N_ss / N of the real interactions."""
    count = sum(1 for i in O.interactions
                if i.isReal and i.id1 in sphere_set and i.id2 in sphere_set)
    return 2.0 * count / len(sphere_set)


def axis_stresses(triax):
    """Per axis the mean of its two walls' stress [Pa], compression positive (YADE gives each
    wall's stress vector with compression negative)."""
    ids = [(triax.wall_left_id, triax.wall_right_id), (triax.wall_bottom_id, triax.wall_top_id),
           (triax.wall_back_id, triax.wall_front_id)]
    return [-0.5 * (triax.stress(a)[axis] + triax.stress(b)[axis])
            for axis, (a, b) in enumerate(ids)]


def wall_box(wall_ids):
    """(lower, upper) corners of the box the six walls of utils.aabbWalls make [m]."""
    lower = [O.bodies[wall_ids[2 * a]].state.pos[a] for a in range(3)]
    upper = [O.bodies[wall_ids[2 * a + 1]].state.pos[a] for a in range(3)]
    return lower, upper
