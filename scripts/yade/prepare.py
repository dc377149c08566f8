"""The paper's preparation in YADE, from a given cloud: radius expansion to a stress goal
(TriaxialStressController with internalCompaction), then servo consolidation to sigma_r.

A reference for isolating runs (docs/validation.md "Preparation against YADE"), run by hand,
never by the project's tests or CI:

    yade -x -n -j1 scripts/yade/prepare.py CLOUD OUT [--expand 10e3] [--pressures 100e3 ...]
        [--max-multiplier 1.003] [--final-max-multiplier 1.000025] [--friction 20]
        [--start-at-goal]

CLOUD: a text file, first line "# box lx ly lz lower_x lower_y lower_z upper_x upper_y upper_z"
or "# box lower_x lower_y lower_z upper_x upper_y upper_z", then one sphere per line: x y z r [m]
(scripts/yade/export_cloud.py writes one from warpdem's generator, and this script writes its
packings the same way). With --start-at-goal the cloud is a packing already at the expansion's
goal: the expansion is skipped.

OUT: a folder; it gets log.csv (every 100 steps: phase, iteration, time [s], the three axis
stresses [Pa, compression positive], whole-box porosity, sphere-sphere coordination 2 N_ss / N,
unbalanced force) and packing_<pressure>.txt after each phase (the walls as the box line).

The material is the paper's (Table 1 of docs/reference): FrictMat, young = 800 MPa (k_n =
2 Y R_a R_b / (R_a + R_b) sphere-sphere, Y R sphere-wall), poisson = k_s / k_n = 0.1, density
2600, friction as --friction (the generation friction), frictionless walls; Cundall damping
0.2; dt = 0.5 PWaveTimeStep (= 0.5 R_min sqrt(rho / Y)); the servo's stressDamping 0.25,
max_vel 1 m/s. YADE's internal compaction updates the radii every radiusControlInterval
= 10 steps with m = 1 + (goal - p) / goal (maxMultiplier - 1), and switches maxMultiplier to
finalMaxMultiplier for good at the first update whose mean stress reaches the goal.
"""

import argparse
import math
import os
import sys

from yade import O, utils
from yade.wrapper import (Bo1_Box_Aabb, Bo1_Sphere_Aabb, ForceResetter, FrictMat,
                          Ig2_Box_Sphere_ScGeom, Ig2_Sphere_Sphere_ScGeom, InsertionSortCollider,
                          InteractionLoop, Ip2_FrictMat_FrictMat_FrictPhys,
                          Law2_ScGeom_FrictPhys_CundallStrack, NewtonIntegrator, PyRunner,
                          TriaxialStressController)
from yade.minieigenHP import Vector3

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))
from yade_common import axis_stresses, coordination, read_packing, wall_box  # noqa: E402

parser = argparse.ArgumentParser(prog="prepare.py")
parser.add_argument("cloud")
parser.add_argument("out")
parser.add_argument("--expand", type=float, default=10e3)
parser.add_argument("--pressures", type=float, nargs="+", default=[100e3])
parser.add_argument("--max-multiplier", type=float, default=1.003)
parser.add_argument("--final-max-multiplier", type=float, default=1.000025)
parser.add_argument("--friction", type=float, default=20.0)
parser.add_argument("--young", type=float, default=8e8)
parser.add_argument("--start-at-goal", action="store_true")
parser.add_argument("--max-steps", type=int, default=2_000_000)
args = parser.parse_args(sys.argv[1:])
os.makedirs(args.out, exist_ok=True)


lower, upper, spheres = read_packing(args.cloud)
O.materials.append(FrictMat(young=args.young, poisson=0.1,
                            frictionAngle=math.radians(args.friction), density=2600.0,
                            label="spheres"))
O.materials.append(FrictMat(young=args.young, poisson=0.1, frictionAngle=0.0, density=0.0,
                            label="walls"))
walls = utils.aabbWalls([Vector3(*lower), Vector3(*upper)], thickness=0, material="walls")
wall_ids = O.bodies.append(walls)
sphere_ids = [O.bodies.append(utils.sphere(Vector3(x, y, z), r, material="spheres"))
              for x, y, z, r in spheres]

triax = TriaxialStressController(
    maxMultiplier=args.max_multiplier, finalMaxMultiplier=args.final_max_multiplier,
    thickness=0, stressMask=7, internalCompaction=not args.start_at_goal,
    stressDamping=0.25, max_vel=1.0, radiusControlInterval=10, updatePorosity=True)
newton = NewtonIntegrator(damping=0.2)
O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Box_Aabb()]),
    InteractionLoop([Ig2_Sphere_Sphere_ScGeom(), Ig2_Box_Sphere_ScGeom()],
                    [Ip2_FrictMat_FrictMat_FrictPhys()], [Law2_ScGeom_FrictPhys_CundallStrack()]),
    triax,
    newton,
    PyRunner(command="check()", iterPeriod=100),
]
O.dt = 0.5 * utils.PWaveTimeStep()
sphere_set = set(sphere_ids)
log = open(os.path.join(args.out, "log.csv"), "w")
log.write("phase,iteration,time,s_xx,s_yy,s_zz,porosity,coordination,unbalanced\n")
phases = (["expand"] if not args.start_at_goal else []) + [f"{p:g}" for p in args.pressures]
goals = ([args.expand] if not args.start_at_goal else []) + list(args.pressures)
state = {"phase": 0}


def set_goal(goal):
    triax.goal1 = triax.goal2 = triax.goal3 = -goal


def write_packing(name):
    lo, hi = wall_box(wall_ids)
    with open(os.path.join(args.out, name), "w") as f:
        f.write("# box " + " ".join(f"{v:.17g}" for v in lo + hi) + "\n")
        for i in sphere_ids:
            b = O.bodies[i]
            p = b.state.pos
            f.write(f"{p[0]:.17g} {p[1]:.17g} {p[2]:.17g} {b.shape.radius:.17g}\n")


def check():
    name = phases[state["phase"]]
    goal = goals[state["phase"]]
    s = axis_stresses(triax)
    unbalanced = utils.unbalancedForce()
    log.write(f"{name},{O.iter},{O.time:.9g},{s[0]:.9g},{s[1]:.9g},{s[2]:.9g},"
              f"{triax.porosity:.9g},{coordination(sphere_set):.6g},{unbalanced:.6g}\n")
    log.flush()
    if name == "expand":
        done = abs(triax.meanStress + goal) <= 0.01 * goal and unbalanced < 0.01
    else:
        done = max(abs(v - goal) for v in s) <= 0.01 * goal and unbalanced < 0.01
    if O.iter > args.max_steps:
        print("max steps reached", flush=True)
        O.pause()
        return
    if not done:
        return
    print(f"{name}: done at iteration {O.iter}, porosity {triax.porosity:.4f}, "
          f"coordination {coordination(sphere_set):.3f}", flush=True)
    write_packing(f"packing_{goal:g}.txt")
    state["phase"] += 1
    if state["phase"] == len(phases):
        O.pause()
        return
    triax.internalCompaction = False
    set_goal(goals[state["phase"]])


set_goal(goals[0])
O.run()
O.wait()
log.close()
