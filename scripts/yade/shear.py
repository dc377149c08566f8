"""A drained triaxial compression in YADE of a given packing, with the paper's contact law
(CohFrictMat + Law2_ScGeom6D_CohFrictPhys_CohesionMoment): a reference for isolating runs
(docs/validation.md "Dilatancy on the same packing"), run by hand, never by the project's
tests or CI:

    yade -x -n -j1 scripts/yade/shear.py PACKING OUT [--pressure 100e3] [--rate 68.9]
        [--axial-strain 0.15] [--friction 22] [--rolling 0.6] [--twisting 0]
        [--incremental] [--young 8e8] [--stiffness-ratio 0.1]
        [--law hertz [--poisson 0.2] [--wall-young Y]] [--dt DT]

PACKING: a text file as scripts/yade/prepare.py writes (a "# box ..." first line, then
x y z r per line [m]); the walls start on the box fitted around the spheres, as warpdem's
import does. The spheres are consolidated isotropically to --pressure with the shear's
material (TriaxialStressController, stressDamping 0.25, max_vel 1 m/s; done at 1 % of the goal
and unbalanced force below 0.01, checked every 100 steps), then compressed along z at
--rate [1/s] (both z walls move; x and y hold --pressure) to --axial-strain.

The law's options that this script makes explicit, where YADE's defaults differ from warpdem's:
always_use_moment_law is on (by default YADE applies the rolling and twisting moments only to
cohesive contacts, so a cohesionless sample would have no rolling resistance);
--twisting sets alphaKtw (YADE's default is 2; warpdem's material.twisting_stiffness is 0, the
paper's), --incremental sets useIncrementalForm (YADE's default is the total form: bending and
twist from the bodies' orientations since the contact began; warpdem integrates them).

--generation-friction F: consolidate with friction F and no rolling resistance (the paper's
generation material), then switch the existing contacts and the material to the shear's values
as the shear starts, as warpdem does; by default the consolidation uses the shear's material.

--law hertz: Hertz-Mindlin instead (FrictMat, Ip2_FrictMat_FrictMat_MindlinPhys,
Law2_ScGeom_MindlinPhys_Mindlin; grain Young's modulus --young, Poisson's ratio --poisson, no
rolling resistance). Its walls are FrictMat of Young's modulus --wall-young (default: the
grains', YADE's usual choice; warpdem's walls are rigid, and YADE takes a sphere-wall pair's
radius as R / 2, so its walls stay softer than warpdem's by sqrt(2) even when rigid).
--dt: the time step [s] (default 0.5 PWaveTimeStep, = 0.5 R_min sqrt(rho / Y), warpdem's linear
law's; warpdem's Hertz-Mindlin takes 0.5 of the Rayleigh time, about 5 times longer).

OUT: a folder; it gets log.csv, a row every 100 steps: phase, iteration, time [s], the walls'
lower and upper coordinates (x y z) [m], the three axis stresses [Pa, compression positive],
whole-box porosity, sphere-sphere coordination 2 N_ss / N, unbalanced force.
"""

import argparse
import math
import os
import sys

from yade import O, utils
from yade.minieigenHP import Vector3
from yade.wrapper import (Bo1_Box_Aabb, Bo1_Sphere_Aabb, CohFrictMat, ForceResetter, FrictMat,
                          Ig2_Box_Sphere_ScGeom, Ig2_Box_Sphere_ScGeom6D, Ig2_Sphere_Sphere_ScGeom,
                          Ig2_Sphere_Sphere_ScGeom6D, InsertionSortCollider, InteractionLoop,
                          Ip2_CohFrictMat_CohFrictMat_CohFrictPhys,
                          Ip2_FrictMat_FrictMat_MindlinPhys,
                          Law2_ScGeom6D_CohFrictPhys_CohesionMoment,
                          Law2_ScGeom_MindlinPhys_Mindlin, NewtonIntegrator, PyRunner,
                          TriaxialStressController)

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))
from yade_common import axis_stresses, coordination, read_packing, wall_box  # noqa: E402

parser = argparse.ArgumentParser(prog="shear.py")
parser.add_argument("packing")
parser.add_argument("out")
parser.add_argument("--pressure", type=float, default=100e3)
parser.add_argument("--rate", type=float, default=68.9)
parser.add_argument("--axial-strain", type=float, default=0.15)
parser.add_argument("--friction", type=float, default=22.0)
parser.add_argument("--generation-friction", type=float, default=None)
parser.add_argument("--rolling", type=float, default=0.6)
parser.add_argument("--twisting", type=float, default=0.0)
parser.add_argument("--incremental", action="store_true")
parser.add_argument("--young", type=float, default=8e8)
parser.add_argument("--stiffness-ratio", type=float, default=0.1)
parser.add_argument("--law", choices=("linear", "hertz"), default="linear")
parser.add_argument("--poisson", type=float, default=0.2)
parser.add_argument("--wall-young", type=float, default=0.0)
parser.add_argument("--dt", type=float, default=0.0)
parser.add_argument("--max-steps", type=int, default=3_000_000)
args = parser.parse_args(sys.argv[1:])
os.makedirs(args.out, exist_ok=True)

_, _, spheres = read_packing(args.packing)
lower = [min(s[a] - s[3] for s in spheres) for a in range(3)]
upper = [max(s[a] + s[3] for s in spheres) for a in range(3)]

consolidation = args.friction if args.generation_friction is None else args.generation_friction
if args.law == "linear":
    O.materials.append(CohFrictMat(
        young=args.young, poisson=args.stiffness_ratio,
        frictionAngle=math.radians(consolidation), density=2600.0, isCohesive=False,
        momentRotationLaw=True, alphaKr=args.rolling if args.generation_friction is None else 0.0,
        alphaKtw=args.twisting, etaRoll=-1.0, etaTwist=-1.0, label="spheres"))
    O.materials.append(CohFrictMat(
        young=args.young, poisson=args.stiffness_ratio, frictionAngle=0.0, density=0.0,
        isCohesive=False, momentRotationLaw=False, label="walls"))
    geometry = [Ig2_Sphere_Sphere_ScGeom6D(), Ig2_Box_Sphere_ScGeom6D()]
    physics = [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys()]
    law = [Law2_ScGeom6D_CohFrictPhys_CohesionMoment(useIncrementalForm=args.incremental,
                                                     always_use_moment_law=True)]
else:
    O.materials.append(FrictMat(young=args.young, poisson=args.poisson,
                                frictionAngle=math.radians(args.friction), density=2600.0,
                                label="spheres"))
    O.materials.append(FrictMat(young=args.wall_young or args.young, poisson=args.poisson,
                                frictionAngle=0.0, density=0.0, label="walls"))
    geometry = [Ig2_Sphere_Sphere_ScGeom(), Ig2_Box_Sphere_ScGeom()]
    physics = [Ip2_FrictMat_FrictMat_MindlinPhys()]
    law = [Law2_ScGeom_MindlinPhys_Mindlin()]
walls = utils.aabbWalls([Vector3(*lower), Vector3(*upper)], thickness=0, material="walls")
wall_ids = O.bodies.append(walls)
sphere_ids = [O.bodies.append(utils.sphere(Vector3(x, y, z), r, material="spheres"))
              for x, y, z, r in spheres]
sphere_set = set(sphere_ids)

triax = TriaxialStressController(thickness=0, stressMask=7, internalCompaction=False,
                                 stressDamping=0.25, max_vel=1.0, updatePorosity=True)
triax.goal1 = triax.goal2 = triax.goal3 = -args.pressure
O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Box_Aabb()]),
    InteractionLoop(geometry, physics, law),
    triax,
    NewtonIntegrator(damping=0.2),
    PyRunner(command="check()", iterPeriod=100),
]
O.dt = args.dt or 0.5 * utils.PWaveTimeStep()
log = open(os.path.join(args.out, "log.csv"), "w")
log.write("phase,iteration,time,lower_x,lower_y,lower_z,upper_x,upper_y,upper_z,"
          "s_xx,s_yy,s_zz,porosity,coordination,unbalanced\n")
state = {"phase": "consolidate", "length0": None}


def switch_material():
    """The shear's friction and rolling stiffness, on the contacts that exist (their shear
    force and moment carried on) and for the new ones (as warpdem's switch at the end of
    consolidation)."""
    spheres = O.materials[0]
    spheres.frictionAngle = math.radians(args.friction)
    tan_phi = math.tan(spheres.frictionAngle)
    if args.law == "linear":
        spheres.alphaKr = args.rolling
    for i in O.interactions:
        if i.isReal and i.id1 in sphere_set and i.id2 in sphere_set:
            i.phys.tangensOfFrictionAngle = tan_phi
            if args.law == "linear":
                r1, r2 = O.bodies[i.id1].shape.radius, O.bodies[i.id2].shape.radius
                i.phys.kr = args.rolling * r1 * r2 * i.phys.ks


def check():
    s = axis_stresses(triax)
    lo, hi = wall_box(wall_ids)
    unbalanced = utils.unbalancedForce()
    row = [O.iter, O.time, *lo, *hi, *s, triax.porosity, coordination(sphere_set), unbalanced]
    log.write(state["phase"] + "," + ",".join(f"{v:.12g}" for v in row) + "\n")
    log.flush()
    if O.iter > args.max_steps:
        print("max steps reached", flush=True)
        O.pause()
        return
    if state["phase"] == "consolidate":
        if max(abs(v - args.pressure) for v in s) <= 0.01 * args.pressure and unbalanced < 0.01:
            print(f"consolidated at iteration {O.iter}, porosity {triax.porosity:.4f}, "
                  f"coordination {coordination(sphere_set):.3f}", flush=True)
            state["phase"] = "shear"
            if args.generation_friction is not None:
                switch_material()
            state["length0"] = hi[2] - lo[2]
            triax.stressMask = 3  # x and y hold the stress, z follows a strain rate
            triax.goal3 = -args.rate
        return
    if math.log(state["length0"] / (hi[2] - lo[2])) >= args.axial_strain:
        print(f"sheared to {args.axial_strain} at iteration {O.iter}", flush=True)
        O.pause()


O.run()
O.wait()
log.close()
