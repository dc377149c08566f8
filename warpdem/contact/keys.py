"""What the settings need of the contact laws, without Warp: each law's name and the check of
its own material keys, registered in warpdem/config.py ``LAW_CHECKS``, which runs them on
every MaterialConfig (so building settings defines no kernel). A law's module (linear.py,
hertz_mindlin.py) declares the rest and takes its check from here; warpdem/contact/registry.py
checks both name lists agree."""

from warpdem.config import LAW_CHECKS, _finite, require


def check_linear(material) -> None:
    """The linear law's keys: Y > 0 [Pa], alpha >= 0 (paper eqs. 1-4)."""
    require(_finite(material.young_modulus) and material.young_modulus > 0,
            "material.young_modulus", material.young_modulus, "a positive number [Pa]")
    require(_finite(material.stiffness_ratio) and material.stiffness_ratio >= 0,
            "material.stiffness_ratio", material.stiffness_ratio, ">= 0")


def check_hertz_mindlin(material) -> None:
    """Hertz-Mindlin's keys: G > 0 [Pa], nu in [0, 0.5)."""
    require(_finite(material.shear_modulus) and material.shear_modulus > 0,
            "material.shear_modulus", material.shear_modulus, "a positive number [Pa]")
    require(_finite(material.poisson_ratio) and 0 <= material.poisson_ratio < 0.5,
            "material.poisson_ratio", material.poisson_ratio, "in [0, 0.5)")


LAW_KEYS = {"linear": check_linear, "hertz_mindlin": check_hertz_mindlin}
"""Each law's name and its key check."""
LAW_CHECKS.update(LAW_KEYS)
