"""The contact network's micromechanics: fabric, force anisotropies, rattlers (docs/triaxial.md
"Fabric and networks").

From the touching sphere-sphere contacts c, each with its unit normal n (from a to b), its
normal force f_n [N] and its tangential force vector f_t [N] (on b):

- Satake's fabric tensor phi = (1/N_c) sum n (x) n (trace 1); its deviator gives the
  anisotropy tensor of the contact normals a_c = 15/2 phi', the second-order coefficient of
  their density E(n) = (1 + a_c : n n) / (4 pi) (Rothenburg and Bathurst 1989, Ouadfel and
  Rothenburg 2001);
- the normal-force tensor chi_n = (1/N_c) sum f_n n (x) n / (1 + a_c : n n), with f_0 =
  tr chi_n its mean, and a_n = 15/2 chi_n' / f_0; the tangential-force tensor chi_t = (1/N_c)
  sum sym(f_t (x) n) / (1 + a_c : n n) and a_t = 15/2 chi_t' / f_0. With these a_t (the
  tangential term integrates to 3/5 of the fabric's weight, so 15/2 instead of the 5 of a
  density expansion) the first-order stress-force-fabric relation reads
      sigma / p = I + 2/5 (a_c + a_n + a_t),   so   q / p = 2/5 (a_c + a_n + a_t)
  for coaxial tensors (``stress_force_fabric``), each scalar a = +-sqrt(3/2 a : a), with the
  sign of a_zz - (a_xx + a_yy) / 2, the sign of the recorded q = s_zz - (s_xx + s_yy) / 2
  (positive in triaxial compression, negative in extension);
- the strong and weak networks: the contacts whose normal force is above the mean, and the
  others, each with its own fabric anisotropy;
- the rose of the normals: their density by the angle theta to the z axis (n and -n alike,
  ROSE_BINS bins of equal width over 0-90 deg), per unit solid angle and relative to an
  isotropic network (1 everywhere: E(n) 4 pi), and the mean normal force in each bin over
  the mean of all;
- rattlers: spheres with fewer than two sphere-sphere contacts, removed recursively (a
  sphere left with one contact by a removal is a rattler too); the mechanical coordination
  number 2 C' / N' over the C' contacts between the N' spheres that are not rattlers
  (Thornton 2000, whose one-pass (2C - N_1) / (N - N_0 - N_1) it extends to chains of
  rattlers). Contacts with the walls are not counted.

Every function takes the whole network (every contact once, sorted by pid pair): the caller
gathers it (warpdem/apps/triax.py), so the values are the same bits on any rank count.
"""

import numpy as np

DEVIATOR_FACTOR = 7.5
"""15 / 2: a second-order density coefficient from a tensor's deviator (the fourth-moment
integral of the unit sphere, 2/15, inverted)."""


def deviator(tensor: np.ndarray) -> np.ndarray:
    """The deviatoric part of a 3 x 3 tensor."""
    return tensor - np.trace(tensor) / 3.0 * np.eye(3)


def scalar(anisotropy: np.ndarray) -> float:
    """sqrt(3/2 a : a) of a traceless anisotropy tensor, negative where a_zz < (a_xx + a_yy)
    / 2 (the sign convention of the recorded deviator stress q)."""
    size = float(np.sqrt(1.5 * np.sum(anisotropy * anisotropy)))
    if anisotropy[2, 2] < 0.5 * (anisotropy[0, 0] + anisotropy[1, 1]):
        return -size
    return size


def moment(u: np.ndarray, v: np.ndarray, weight: np.ndarray | None = None) -> np.ndarray:
    """(1/N) sum w u (x) v over N rows of ``u``, ``v`` (shape (N, 3)) [3 x 3]; by numpy's
    einsum loops in row order, never BLAS, whose split of a long sum over threads could
    change the bits with the thread count."""
    if weight is None:
        return np.einsum("ci,cj->ij", u, v, optimize=False) / len(u)
    return np.einsum("c,ci,cj->ij", weight, u, v, optimize=False) / len(u)


def fabric_tensor(normals: np.ndarray) -> np.ndarray:
    """phi = (1/N_c) sum n (x) n of unit ``normals`` (shape (N_c, 3)); zeros without any."""
    if len(normals) == 0:
        return np.zeros((3, 3))
    return moment(normals, normals)


def major_direction_deg(tensor: np.ndarray) -> float:
    """Angle between the major principal direction of a symmetric tensor and the z axis [deg]
    (0: the loading axis of a triaxial test)."""
    values, vectors = np.linalg.eigh(tensor)
    return float(np.degrees(np.arccos(min(1.0, abs(vectors[2, np.argmax(values)])))))


def moment_rows(u: np.ndarray, tensor: np.ndarray) -> np.ndarray:
    """Each row of ``u`` (shape (N, 3)) times the 3 x 3 ``tensor``, u_i T_ij."""
    return np.einsum("ci,ij->cj", u, tensor, optimize=False)


def anisotropies(normals: np.ndarray, normal_force: np.ndarray, tangential_force: np.ndarray
                 ) -> dict:
    """The tensors a_c, a_n, a_t (3 x 3, traceless) and the fabric phi of a network, with
    the mean normal force f_0 [N]; all zero without contacts."""
    zero = np.zeros((3, 3))
    if len(normals) == 0:
        return {"fabric": zero, "a_c": zero, "a_n": zero, "a_t": zero, "mean_normal_force": 0.0}
    phi = fabric_tensor(normals)
    a_c = DEVIATOR_FACTOR * deviator(phi)
    weight = 1.0 / (1.0 + np.sum(moment_rows(normals, a_c) * normals, axis=1))
    chi_n = moment(normals, normals, normal_force * weight)
    f_0 = float(np.trace(chi_n))
    chi_t = moment(tangential_force, normals, weight)
    chi_t = 0.5 * (chi_t + chi_t.T)
    if f_0 <= 0.0:
        return {"fabric": phi, "a_c": a_c, "a_n": zero, "a_t": zero, "mean_normal_force": 0.0}
    return {"fabric": phi, "a_c": a_c, "a_n": DEVIATOR_FACTOR * deviator(chi_n) / f_0,
            "a_t": DEVIATOR_FACTOR * deviator(chi_t) / f_0, "mean_normal_force": f_0}


ROSE_BINS = 18
"""Bins of the rose over 0-90 deg from the z axis (5 deg each)."""


def rose(normals: np.ndarray, normal_force: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The normals' density by angle to the z axis relative to an isotropic network, and the
    mean normal force in each bin over the mean of all (NaN in an empty bin), ROSE_BINS each."""
    edges = np.linspace(0.0, 0.5 * np.pi, ROSE_BINS + 1)
    if len(normals) == 0:
        return np.full(ROSE_BINS, np.nan), np.full(ROSE_BINS, np.nan)
    theta = np.arccos(np.minimum(1.0, np.abs(normals[:, 2])))
    index = np.minimum(np.searchsorted(edges, theta, side="right") - 1, ROSE_BINS - 1)
    count = np.bincount(index, minlength=ROSE_BINS)
    share = np.cos(edges[:-1]) - np.cos(edges[1:])  # of the hemisphere's solid angle
    force = np.bincount(index, weights=normal_force, minlength=ROSE_BINS)
    mean = float(np.mean(normal_force))
    by_bin = (np.where(count > 0, force / np.maximum(count, 1) / mean, np.nan) if mean > 0.0
              else np.full(ROSE_BINS, np.nan))
    return count / len(normals) / share, by_bin


def rattlers(pid_a: np.ndarray, pid_b: np.ndarray, spheres: int) -> np.ndarray:
    """Which of the spheres 0..spheres-1 (pids) are rattlers (bool): fewer than two contacts
    among the pairs (pid_a, pid_b), removed recursively."""
    a = np.asarray(pid_a, dtype=np.int64)
    b = np.asarray(pid_b, dtype=np.int64)
    alive = np.ones(len(a), dtype=bool)
    rattler = np.zeros(spheres, dtype=bool)
    while True:
        count = (np.bincount(a[alive], minlength=spheres)
                 + np.bincount(b[alive], minlength=spheres))
        new = (count < 2) & ~rattler
        if not new.any():
            return rattler
        rattler |= new
        alive &= ~(rattler[a] | rattler[b])


def network_values(pid_a: np.ndarray, pid_b: np.ndarray, normals: np.ndarray,
                   normal_force: np.ndarray, tangential_force: np.ndarray, spheres: int) -> dict:
    """The recorded micromechanical values of a network (docs/results.md): the fabric's
    components and anisotropies of every, the strong and the weak network, the force
    anisotropies, the stress-force-fabric q/p, the rattler fraction and the mechanical
    coordination number."""
    every = anisotropies(normals, normal_force, tangential_force)
    # the split uses the plain mean (f_0 = tr chi_n is the mean only to first order)
    mean = float(np.mean(normal_force)) if len(normal_force) else 0.0
    strong = normal_force > mean
    a_c, a_n, a_t = (scalar(every[key]) for key in ("a_c", "a_n", "a_t"))
    rattler = rattlers(pid_a, pid_b, spheres)
    kept = ~(rattler[pid_a] | rattler[pid_b])
    bearing = spheres - int(rattler.sum())
    phi = every["fabric"]
    return {
        "fabric_xx": phi[0, 0], "fabric_yy": phi[1, 1], "fabric_zz": phi[2, 2],
        "fabric_xy": phi[0, 1], "fabric_xz": phi[0, 2], "fabric_yz": phi[1, 2],
        "fabric_anisotropy": a_c,
        "fabric_direction_deg": major_direction_deg(phi) if len(normals) else np.nan,
        "strong_fabric_anisotropy": scalar(DEVIATOR_FACTOR * deviator(
            fabric_tensor(normals[strong]))),
        "weak_fabric_anisotropy": scalar(DEVIATOR_FACTOR * deviator(
            fabric_tensor(normals[~strong]))),
        "strong_contact_fraction": float(strong.mean()) if len(normals) else np.nan,
        "normal_force_anisotropy": a_n, "tangential_force_anisotropy": a_t,
        "stress_force_fabric": 0.4 * (a_c + a_n + a_t),
        "rattler_fraction": float(rattler.mean()) if spheres else np.nan,
        "mechanical_coordination_number": 2.0 * int(kept.sum()) / bearing if bearing else 0.0,
        **dict(zip(("normal_rose", "normal_force_rose"), rose(normals, normal_force))),
    }


NETWORK_SERIES = ("fabric_xx", "fabric_yy", "fabric_zz", "fabric_xy", "fabric_xz", "fabric_yz",
                  "fabric_anisotropy", "fabric_direction_deg", "strong_fabric_anisotropy",
                  "weak_fabric_anisotropy", "strong_contact_fraction", "normal_force_anisotropy",
                  "tangential_force_anisotropy", "stress_force_fabric", "rattler_fraction",
                  "mechanical_coordination_number", "normal_rose", "normal_force_rose")
"""The series ``network_values`` gives, in order (NaN on rows that do not take them); the two
roses have ROSE_BINS values a row."""


def missing_row() -> dict:
    """The network series of a row that takes none: NaN, the roses a NaN per bin."""
    row = dict.fromkeys(NETWORK_SERIES, np.nan)
    row["normal_rose"] = np.full(ROSE_BINS, np.nan)
    row["normal_force_rose"] = np.full(ROSE_BINS, np.nan)
    return row
