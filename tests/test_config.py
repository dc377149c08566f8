"""Settings stand alone: building a Config checks every key, each law's and each stage's too,
without importing Warp or any contact kernel."""

import subprocess
import sys

PROBE = """
import sys
from warpdem.config import ConfigError, load_config
load_config(None, "tiny", ["material.contact_law='hertz_mindlin'", "test.mode='stages'",
            'test.stages=["x=stress:1e5 y=stress:1e5 z=rate:7 until=axial_strain:0.01"]'])
try:
    load_config(None, "tiny", ["material.shear_modulus=-1.0"])
except ConfigError as error:
    print(error)
print(sorted(m for m in sys.modules if m == "warp" or m.startswith("warpdem.contact.")))
"""


def test_building_settings_imports_no_warp():
    """A Config with a law's and a stage's keys is built and a bad law key refused, with
    neither Warp nor a law's kernel module imported."""
    done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    error, modules = done.stdout.strip().splitlines()
    assert error.startswith("material.shear_modulus = -1.0: must be a positive number")
    assert modules == "['warpdem.contact.keys']"


def test_settings_import_no_other_layer():
    """The import graph points one way: warpdem/config.py imports nothing of the package (the
    laws and the protocol register their checks in it, docs/design.md "Layers")."""
    import ast
    from pathlib import Path

    import warpdem.config

    tree = ast.parse(Path(warpdem.config.__file__).read_text())
    imported = [node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)]
    imported += [alias.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                 for alias in node.names]
    assert not [name for name in imported if name and name.startswith("warpdem")], imported
    assert sorted(warpdem.config.LAW_CHECKS) == ["hertz_mindlin", "linear"]
    assert len(warpdem.config.TEST_CHECKS) == 1
