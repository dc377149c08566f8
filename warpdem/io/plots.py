"""plots/*.png of a finished test (matplotlib, Agg): the response of every mode and the
figures of its protocol (docs/results.md lists them)."""

from pathlib import Path

import numpy as np

from warpdem.analysis import pore_pressure, vertical_pore_pressure_ratio


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    for ax in fig.axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    fig.clf()
    return path


def _angle(summary: dict, key: str) -> str:
    value = summary.get(key)
    return f"{value:.1f} deg" if isinstance(value, float) else "n/a"


def _network_plot(plt, directory: Path, curves: dict, ea: np.ndarray, title: str) -> Path:
    """network.png: q / p beside the stress-force-fabric 2/5 (a_c + a_n + a_t), the
    anisotropies, and the rattler fraction and mechanical coordination, against eps_a, on the
    rows that took the network's values (docs/triaxial.md "Fabric and networks")."""
    taken = np.isfinite(curves["fabric_anisotropy"])
    x = ea[taken]
    p = np.where(curves["mean_stress"] != 0.0, curves["mean_stress"], np.nan)
    fig, (top, middle, bottom) = plt.subplots(3, 1, figsize=(6, 9), sharex=True)
    top.plot(ea, curves["deviator_stress"] / p, "k-", label="q / p")
    top.plot(x, curves["stress_force_fabric"][taken], "r--",
             label="2/5 (a_c + a_n + a_t)")
    top.set_ylabel("stress ratio [-]")
    top.set_title(f"contact network: {title}")
    top.legend()
    for name, label in (("fabric_anisotropy", "a_c"), ("strong_fabric_anisotropy",
                                                       "a_c strong"),
                        ("normal_force_anisotropy", "a_n"),
                        ("tangential_force_anisotropy", "a_t")):
        middle.plot(x, curves[name][taken], label=label)
    middle.set_ylabel("anisotropy [-]")
    middle.legend()
    bottom.plot(x, curves["mechanical_coordination_number"][taken], "k-", label="Z_m")
    bottom.set_ylabel("mechanical coordination [-]")
    twin = bottom.twinx()
    twin.plot(x, 100 * curves["rattler_fraction"][taken], "b:", label="rattlers")
    twin.set_ylabel("rattlers [%]", color="b")
    bottom.set_xlabel("axial strain [%]")
    return _save(fig, directory / "network.png")


def _rose_plot(plt, directory: Path, curves: dict, summary: dict, title: str) -> Path:
    """rose.png: the contact normals' density and the mean normal force by direction in the
    axial plane (z up) at the start, the peak and the end of the shear (the network rows
    nearest them), each relative to an isotropic network."""
    taken = np.nonzero(np.isfinite(curves["fabric_anisotropy"]))[0]
    strain = np.abs(curves["axial_strain"])
    peak = summary.get("axial_strain_at_peak")
    at_peak = taken[np.argmin(np.abs(strain[taken] - abs(peak)))] if isinstance(
        peak, float) else taken[-1]
    bins = curves["normal_rose"].shape[1]
    theta = (np.arange(bins) + 0.5) * 0.5 * np.pi / bins  # from the z axis
    # the four quadrants of the axial plane, as a closed curve
    angle = np.concatenate([theta, np.pi - theta[::-1], np.pi + theta, 2 * np.pi - theta[::-1]])
    fig, axes = plt.subplots(1, 2, figsize=(10, 5), subplot_kw={"projection": "polar"})
    for ax, name, label in ((axes[0], "normal_rose", "contact normals"),
                            (axes[1], "normal_force_rose", "mean normal force")):
        for row, when in ((taken[0], "start"), (at_peak, "peak"), (taken[-1], "end")):
            v = curves[name][row]
            radius = np.concatenate([v, v[::-1], v, v[::-1]])
            ax.plot(np.append(angle, angle[0]), np.append(radius, radius[0]),
                    label=f"{when} (eps_a {100 * strain[row]:.1f} %)")
        ax.set_theta_zero_location("N")
        ax.set_title(f"{label} by direction\n(relative to isotropy; z up)")
    axes[1].legend(loc="lower left", bbox_to_anchor=(0.6, -0.15), fontsize=8)
    fig.suptitle(title)
    return _save(fig, directory / "rose.png")


def stage_progress(stage: np.ndarray) -> np.ndarray:
    """Each row's stage plus its place in the stage's rows, 0 at the first to 1 at the last
    (a continuous count of stages)."""
    out = stage.astype(float)
    for value in np.unique(stage):
        rows = np.nonzero(stage == value)[0]
        out[rows] += np.linspace(0.0, 1.0, len(rows))
    return out


def _simple_shear_plot(plt, directory: Path, curves: dict, summary: dict, test,
                       title: str) -> Path:
    """simple_shear.png: tau against gamma (the loops of a cyclic test), the stress path tau
    against sigma_v, and r_u (undrained) or eps_v (drained) against the cycles (a cyclic
    test: half a cycle per stage, ``stage_progress``) or against gamma."""
    gamma, tau = 100 * curves["shear_strain"], curves["shear_stress"] / 1e3
    sv = curves["axial_stress"]
    fig, (a, b, c) = plt.subplots(3, 1, figsize=(6, 11))
    a.plot(gamma, tau, "k-", lw=0.8)
    a.set_xlabel("shear strain gamma_xz [%]")
    a.set_ylabel("shear stress tau_xz [kPa]")
    a.set_title(f"{title}\nphi = atan(tau / sigma_v) = "
                f"{_angle(summary, 'peak_friction_angle_deg')}")
    b.plot(sv / 1e3, tau, "k-", lw=0.8)
    b.set_xlabel("vertical effective stress sigma'_v [kPa]")
    b.set_ylabel("shear stress tau_xz [kPa]")
    b.set_title("stress path")
    cyclic = test.mode == "cyclic_simple_shear"
    x = 0.5 * stage_progress(curves["stage"]) if cyclic else gamma
    if test.drainage == "undrained":
        c.plot(x, vertical_pore_pressure_ratio(curves), "k-", lw=0.8)
        c.axhline(0.95, color="0.6", ls="--", lw=0.8)
        c.set_ylabel("pore pressure ratio r_u [-]")
    else:
        c.plot(x, 100 * curves["volumetric_strain"], "k-", lw=0.8)
        c.set_ylabel("volumetric strain [%] (contraction +)")
    c.set_xlabel("cycles (half a cycle per stage)" if cyclic else "shear strain gamma_xz [%]")
    fig.tight_layout()
    return _save(fig, directory / "simple_shear.png")


def write_plots(directory: Path, curves: dict, summary: dict, test) -> list[Path]:
    """response.png (q and eps_v against eps_a, the paper's Figure 3) and stress_path.png
    (q against p) for every mode; network.png where the network was recorded; loops.png and
    cycles.png for cyclic tests, oedometer.png (K0 path and e - log sigma'_v) for oedometer
    tests, simple_shear.png for the tests that shear a cell. ``test``: the TestConfig."""
    plt = _pyplot()
    directory.mkdir(parents=True, exist_ok=True)
    ea = 100 * curves["axial_strain"]
    title = (f"{summary['mode']} ({summary.get('drainage', 'drained')}), sigma_c = "
             f"{summary['confining_pressure'] / 1e3:g} kPa")
    written = []
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6, 7), sharex=True)
    top.plot(ea, curves["deviator_stress"] / 1e3, "k-")
    top.set_ylabel("deviator stress q [kPa]")
    top.set_title(f"{title}, phi_m = {_angle(summary, 'peak_friction_angle_deg')}")
    bottom.plot(ea, 100 * curves["volumetric_strain"], "k-")
    bottom.set_xlabel("axial strain [%]")
    bottom.set_ylabel("volumetric strain [%] (contraction +)")
    bottom.set_title(f"psi = {_angle(summary, 'dilatancy_angle_deg')}")
    written.append(_save(fig, directory / "response.png"))

    fig, ax = plt.subplots(figsize=(6, 5))
    ax.plot(curves["mean_stress"] / 1e3, curves["deviator_stress"] / 1e3, "k-")
    ax.set_xlabel("mean effective stress p' [kPa]")
    ax.set_ylabel("deviator stress q [kPa]")
    ax.set_title(f"stress path: {title}")
    if test.drainage == "undrained":
        ax.plot(curves["mean_stress"][:1] / 1e3, curves["deviator_stress"][:1] / 1e3, "ko")
        u = pore_pressure(curves, test.confining_pressure)
        ax.set_title(f"{title}\nfinal excess pore pressure u = {u[-1] / 1e3:.1f} kPa")
    written.append(_save(fig, directory / "stress_path.png"))

    if test.mode == "cyclic":
        fig, ax = plt.subplots(figsize=(6, 5))
        ax.plot(ea, curves["deviator_stress"] / 1e3, "k-", lw=0.8)
        ax.set_xlabel("axial strain [%]")
        ax.set_ylabel("deviator stress q [kPa]")
        ax.set_title(f"hysteresis loops: {title}")
        written.append(_save(fig, directory / "loops.png"))
        rows = [r for r in summary.get("cycles", []) if r["complete"]]
        if rows:
            k = [r["cycle"] for r in rows]
            fig, (a, b, c) = plt.subplots(3, 1, figsize=(6, 8), sharex=True)
            a.plot(k, [r["secant_modulus"] / 1e6 for r in rows], "ko-")
            a.set_ylabel("secant modulus [MPa]")
            b.plot(k, [100 * r["damping_ratio"] for r in rows], "ko-")
            b.set_ylabel("damping ratio D [%]")
            if test.drainage == "undrained":
                c.plot(k, [r["pore_pressure_ratio"] for r in rows], "ko-")
                c.set_ylabel("pore pressure ratio r_u [-]")
            else:
                c.plot(k, [100 * r["volumetric_strain"] for r in rows], "ko-")
                c.set_ylabel("volumetric strain [%]")
            c.set_xlabel("cycle")
            written.append(_save(fig, directory / "cycles.png"))

    if "fabric_anisotropy" in curves and np.isfinite(curves["fabric_anisotropy"]).any():
        written.append(_network_plot(plt, directory, curves, ea, title))
        if "normal_rose" in curves:
            written.append(_rose_plot(plt, directory, curves, summary, title))

    if "shear_strain" in curves:
        written.append(_simple_shear_plot(plt, directory, curves, summary, test, title))

    if test.mode == "oedometer":
        sv, sh = curves["axial_stress"], curves["lateral_stress"]
        e = curves["porosity"] / (1.0 - curves["porosity"])
        fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4.5))
        a.plot(sv / 1e3, sh / sv, "k-")
        a.set_xlabel("sigma'_v [kPa]")
        a.set_ylabel("K0 = sigma'_h / sigma'_v [-]")
        a.set_title(f"K0 path, K0 at the top = {summary.get('k0', np.nan):.3f}")
        b.semilogx(sv / 1e3, e, "k-")
        b.set_xlabel("sigma'_v [kPa]")
        b.set_ylabel("void ratio e [-]")
        b.set_title(f"Cc = {summary.get('compression_index', np.nan):.4f}, "
                    f"Cs = {summary.get('swelling_index', np.nan):.4f}")
        written.append(_save(fig, directory / "oedometer.png"))
    plt.close("all")
    return written
