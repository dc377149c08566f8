"""Global, decomposition-independent diagnostics of a Simulation (collective): the contact
force sums per particle (the law's force kernels, warpdem/contact/kernels.py), then correctly
rounded sums (warpdem/parallel/reduce.py)."""

import math

import numpy as np
import warp as wp
from mpi4py import MPI

from warpdem.contact.kernels import gather_contacts
from warpdem.neighbor.pairs import entry_index
from warpdem.parallel.reduce import max_all, rounded_sum
from warpdem.types import Vec3


def measure_contacts(sim) -> None:
    """Fill the particles' contact_force_sum and contact_number from the current state."""
    p = sim.particles
    nl = sim.neighbor
    if sim.domain.send_lists:
        # ghosts must be at the owned rows' time level (idempotent: the next step repeats it)
        sim.domain.refresh_ghosts(p)
    lists = [nl.partner_row, nl.row_start, nl.partner_count]
    history = nl.current.history
    cell = sim.boundary.kernel_constants()
    outputs = [p.contact_force_sum, p.contact_number]
    if sim.pair_gather:
        wp.launch(sim.kernels.measure_pairs, dim=p.total_count,
                  inputs=[p.position, nl.entry_image, cell, p.radius, *lists, sim.params,
                          history],
                  outputs=[nl.pair_value], device=sim.device)
        wp.launch(gather_contacts, dim=p.owned_count,
                  inputs=[nl.row_start, nl.partner_count, nl.incoming_start, nl.incoming_count,
                          nl.incoming_entry, nl.pair_value],
                  outputs=outputs, device=sim.device)
    else:
        p.contact_force_sum.zero_()
        p.contact_number.zero_()
        wp.launch(sim.kernels.measure_contacts, dim=nl.visit.shape[0],
                  inputs=[nl.visit, p.position, nl.entry_image, cell, p.radius, *lists,
                          sim.params, history],
                  outputs=outputs, device=sim.device)


def diagnostics(sim) -> dict:
    """Diagnostics of the last step.

    unbalanced_force: mean |net force| over particles / mean |contact force| over sphere
    contacts (YADE's unbalancedForce without walls in the denominator);
    coordination_number: 2 contacts / particles; kinetic_energy: translational plus
    rotational [J]; solid_volume [m^3]; radius_mean, radius_min, radius_max [m].
    """
    measure_contacts(sim)
    f = sim.owned("force")
    v = sim.owned("velocity")
    w = sim.owned("angular_velocity")
    m = sim.owned("mass")
    inertia = sim.owned("inertia")
    r = sim.owned("radius")
    columns = np.column_stack([
        np.linalg.norm(f, axis=1),
        sim.owned("contact_force_sum"),
        sim.owned("contact_number").astype(np.float64),
        0.5 * m * np.einsum("ij,ij->i", v, v) + 0.5 * inertia * np.einsum("ij,ij->i", w, w),
        4.0 / 3.0 * np.pi * r**3,
        r,
    ])
    comm = sim.comm
    sums = rounded_sum(comm, columns)
    n = sim.global_count()
    contacts2 = sums[2]
    mean_contact = sums[1] / contacts2 if contacts2 > 0 else 0.0
    unbalanced = (sums[0] / n) / mean_contact if mean_contact > 0 else 1.0
    r_min = comm.allreduce(float(r.min()) if len(r) else math.inf, op=MPI.MIN)
    r_max = max_all(comm, float(r.max()) if len(r) else 0.0)
    return {"unbalanced_force": unbalanced, "coordination_number": contacts2 / n,
            "kinetic_energy": sums[3], "solid_volume": sums[4], "particles": n,
            "radius_mean": sums[5] / n, "radius_min": r_min, "radius_max": r_max}


def escaped(sim, margin: float) -> int:
    """Number of particles whose centre is more than ``margin`` [m] outside the walls (none
    can leave a periodic cell)."""
    out = sim.boundary.outside(sim.owned("position"), margin)
    return int(sim.comm.allreduce(int(out.sum()), op=MPI.SUM))


def touching_pairs(sim) -> dict:
    """The touching pairs whose lower-pid sphere this rank owns (each pair once over all
    ranks): their rows, partner rows, entries, normal force and |tangential force| [N], the
    force on the partner [N] and the branch vector to it [m] (to its image in a periodic
    cell), from the law's ``forces`` (warpdem/contact/model.py)."""
    p = sim.particles
    nl = sim.neighbor
    owned = p.owned_count
    count = nl.partner_count.numpy()[:owned]
    rows, _, entry = entry_index(nl.row_start.numpy()[:owned], count)
    partner = nl.partner_row.numpy()[entry]
    n = len(rows)
    device = sim.device
    normal = wp.zeros(n, dtype=wp.float64, device=device)
    tangential = wp.zeros(n, dtype=wp.float64, device=device)
    force = wp.zeros(n, dtype=Vec3, device=device)
    branch = wp.zeros(n, dtype=Vec3, device=device)
    if n:
        wp.launch(sim.kernels.entry_forces, dim=n,
                  inputs=[wp.array(rows.astype(np.int32), device=device),
                          wp.array(partner.astype(np.int32), device=device),
                          wp.array(entry.astype(np.int32), device=device), p.position,
                          nl.entry_image, sim.boundary.kernel_constants(), p.radius, sim.params,
                          nl.current.history],
                  outputs=[normal, tangential, force, branch], device=device)
    touching = normal.numpy() > 0
    return {"row": rows[touching], "partner": partner[touching], "entry": entry[touching],
            "normal_force": normal.numpy()[touching],
            "shear_force": tangential.numpy()[touching],
            "force": force.numpy()[touching], "branch": branch.numpy()[touching]}


def contact_stress(sim) -> np.ndarray:
    """sigma_ii = (1/V) sum over contacts of f_i l_i [Pa] (compression positive), V the box or
    cell volume: the Love-Weber stress of the contacts without the kinetic part. A
    sphere-sphere contact counts the force on the partner times the branch vector to it; a
    sphere-wall contact the force on the wall times the distance from the centre to the wall
    plane, so that in static equilibrium the sum equals the walls' stress (collective;
    math.fsum, so the same on any rank count)."""
    pairs = touching_pairs(sim)
    terms = [pairs["force"] * pairs["branch"]]
    wall_terms = sim.boundary.wall_contact_terms(sim.kernels, sim.particles, sim.params)
    if wall_terms is not None:
        terms.append(wall_terms)
    # every contact once over the ranks; a correctly rounded sum does not depend on their order
    total = np.concatenate(sim.comm.allgather(np.concatenate(terms)))
    volume = float(np.prod(sim.walls.lengths))
    return np.array([math.fsum(total[:, axis]) for axis in range(3)]) / volume


def gathered_contacts(sim) -> dict:
    """Every touching sphere-sphere contact of all ranks, sorted by pid pair, on every rank
    (collective; the same bits on any rank count): ``pid_a`` < ``pid_b``, the unit ``normal``
    from a to b, the ``force`` on b [N] (vectors) and the centre ``distance`` |d| [m]."""
    pairs = touching_pairs(sim)
    pid = sim.particles.host("pid")
    a, b = pid[pairs["row"]], pid[pairs["partner"]]
    branch = pairs["branch"]
    distance = np.linalg.norm(branch, axis=1)
    normal = branch / distance[:, None] if len(branch) else branch
    local = np.column_stack([a, b]).astype(np.int64)
    values = np.column_stack([normal, pairs["force"], distance])
    if sim.comm.size > 1:
        local = np.concatenate(sim.comm.allgather(local))
        values = np.concatenate(sim.comm.allgather(values))
    order = np.lexsort((local[:, 1], local[:, 0]))
    local, values = local[order], np.ascontiguousarray(values[order])
    return {"pid_a": local[:, 0], "pid_b": local[:, 1], "normal": values[:, 0:3],
            "force": values[:, 3:6], "distance": values[:, 6]}


def network(sim) -> dict:
    """The contact network's micromechanical values (warpdem/fabric.py ``network_values``) of
    every touching sphere-sphere pair of all ranks (collective, ``gathered_contacts``)."""
    from warpdem.fabric import network_values

    c = gathered_contacts(sim)
    normal, force = c["normal"], c["force"]
    # the components of the force applied, so the network's stresses sum to contact_stress
    # (the law's reported normal force differs by up to about 1e-5 of it: the tangential
    # spring, turned with the contact, keeps a small part along the current normal)
    normal_force = np.sum(force * normal, axis=1)
    return network_values(c["pid_a"], c["pid_b"], normal, normal_force,
                          force - normal_force[:, None] * normal, sim.global_count())


def sphere_stresses(sim, contacts: dict) -> np.ndarray:
    """The Love-Weber stress of each owned sphere [Pa], shape (owned, 3, 3), compression
    positive: sigma_p = (1/V_p) sum over its contacts of f (x) l n, f the force on the
    partner of the lower-pid sphere, n the normal from it, l the distance from the sphere's
    centre to the contact point (l_a = R_a - u / 2, l_b = R_b - u / 2 with the overlap u, so
    l_a + l_b = |d|), plus the diagonal sphere-wall terms of ``contact_stress``. The spheres'
    V_p sigma_p sum to the sample's contact stress times its volume (docs/triaxial.md "Fabric
    and networks"). ``contacts``: ``gathered_contacts(sim)``; collective."""
    spheres = sim.global_count()
    radius = sim.gather(["radius"])["radius"]
    a, b = contacts["pid_a"], contacts["pid_b"]
    overlap = radius[a] + radius[b] - contacts["distance"]
    n = contacts["normal"]
    outer = contacts["force"][:, :, None] * n[:, None, :]
    moment = np.zeros((spheres, 3, 3))
    np.add.at(moment, a, outer * (radius[a] - 0.5 * overlap)[:, None, None])
    np.add.at(moment, b, outer * (radius[b] - 0.5 * overlap)[:, None, None])
    pid = sim.owned("pid")
    mine = moment[pid]
    walls = sim.boundary.wall_contact_terms(sim.kernels, sim.particles, sim.params)
    if walls is not None:
        mine[:, [0, 1, 2], [0, 1, 2]] += walls
    volume = 4.0 / 3.0 * np.pi * sim.owned("radius") ** 3
    return mine / volume[:, None, None]


def non_affine_motion(sim, contacts: dict, reference_lengths) -> np.ndarray:
    """D2_min of each owned sphere since the start of shear (Falk and Langer 1998), over its
    touching sphere-sphere contacts: with d and d_0 the branch vectors to its partners now and
    at the reference, J = X Y^-1 (X = sum d (x) d_0, Y = sum d_0 (x) d_0) is the affine map that
    fits them best and D2_min = (1/N) sum |d - J d_0|^2 = (1/N)(sum |d|^2 - tr(X Y^-1 X^T)),
    over the mean radius squared [-]; NaN with fewer than four partners (J fits any three
    exactly), or before the shear (``reference_lengths`` None). d_0 is the same pair's branch
    from the stored positions at the shear's start (``position_start``) and, across a periodic
    face, the image offset of the box then (``reference_lengths`` [m]), so an affine
    deformation of the cell gives 0.
    ``contacts``: ``gathered_contacts(sim)``; collective."""
    pid = sim.owned("pid")
    if reference_lengths is None:  # the same on every rank: no collective is skipped alone
        return np.full(len(pid), np.nan)
    spheres = sim.global_count()
    state = sim.gather(["position", "position_start", "radius"])
    a, b = contacts["pid_a"], contacts["pid_b"]
    d = contacts["normal"] * contacts["distance"][:, None]
    x, x0 = state["position"], state["position_start"]
    # k_b - k_a in the cell the shear started from (zero with walls); that cell was the box
    # ``reference_lengths`` (a sheared cell starts its shear untilted)
    images = sim.boundary.image_vectors(d - (x[b] - x[a]))
    d0 = x0[b] - x0[a] + images * np.asarray(reference_lengths, dtype=float)
    cross = np.zeros((spheres, 3, 3))
    gram = np.zeros((spheres, 3, 3))
    square = np.zeros(spheres)
    count = np.zeros(spheres)
    outer_x = d[:, :, None] * d0[:, None, :]
    outer_y = d0[:, :, None] * d0[:, None, :]
    norm = np.sum(d * d, axis=1)
    for side in (a, b):  # the partner's branch is -d, -d_0: the same products
        np.add.at(cross, side, outer_x)
        np.add.at(gram, side, outer_y)
        np.add.at(square, side, norm)
        np.add.at(count, side, 1.0)
    cross, gram, square, count = cross[pid], gram[pid], square[pid], count[pid]
    out = np.full(len(pid), np.nan)
    ok = count >= 4
    ok[ok] = np.abs(np.linalg.det(gram[ok])) > 1e-12 * np.einsum(
        "pii->p", gram[ok]) ** 3
    if ok.any():
        fit = np.linalg.solve(gram[ok], np.transpose(cross[ok], (0, 2, 1)))  # Y^-1 X^T
        explained = np.einsum("pij,pji->p", cross[ok], fit)
        r_mean = float(np.mean(state["radius"]))
        out[ok] = np.maximum(square[ok] - explained, 0.0) / count[ok] / r_mean**2
    return out
