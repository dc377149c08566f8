"""run.native: the native CPU code and the Warp kernels give the same bits on whole runs, for
both laws, with walls and in a cell; 'off' runs no native code; 'on' off the CPU is refused."""

import numpy as np
import pytest

import warpdem.api as dem
from cli_helpers import one_error_line, run_cli

pytestmark = pytest.mark.integration  # whole runs: left out by run_tests.sh --fast

HERTZ = {"material.contact_law": "hertz_mindlin", "prepare.max_multiplier": 1.001,
         "prepare.final_max_multiplier": 1.0002}


def _run(values: dict):
    test = dem.TriaxialTest(dem.settings("tiny", values={"test.axial_strain": 0.01, **values}))
    test.prepare()
    return test, test.shear()


@pytest.mark.parametrize("case", [{}, HERTZ, {"sample.boundary": "periodic"},
                                  HERTZ | {"sample.boundary": "periodic"}])
def test_native_off_gives_the_same_bits(case):
    """A tiny compression with run.native 'off' (Warp kernels only) and 'auto' (the native
    walk, wall pass, leapfrog, list search and halo copies): every series bit for bit."""
    off_test, off = _run(case | {"run.native": "off"})
    on_test, on = _run(case)
    sim_off, sim_on = off_test._test.sim, on_test._test.sim
    assert not sim_off.native and sim_off.kernels.scatter_native is None
    assert sim_on.native and sim_on.kernels.scatter_native is not None
    assert not sim_off.neighbor.native and sim_on.neighbor.native
    for name, values in on.series.items():
        a, b = (np.ascontiguousarray(v).view(np.uint8) for v in (values, off.series[name]))
        assert np.array_equal(a, b), name


def test_native_on_needs_the_cpu(tmp_path):
    """run.native = 'on' with a GPU device exits 2 with one line."""
    one_error_line(run_cli("triax", "--preset", "tiny", "--set", "run.native='on'", "--set",
                           "run.device='cuda:0'", "--output-dir", str(tmp_path / "out")),
                   "run.native = 'on': must be 'on' needs run.device = 'cpu'")
