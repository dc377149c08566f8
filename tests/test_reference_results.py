"""Results never change silently: every reference case (scripts/regen_reference.py) gives the
summary values and the bits of every results.h5 dataset recorded in
tests/data/reference_results.json."""

import importlib.util
import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration  # whole runs: left out by run_tests.sh --fast

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("regen_reference",
                                               ROOT / "scripts" / "regen_reference.py")
regen = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(regen)
REFERENCE = json.loads(regen.REFERENCE.read_text())


def test_every_case_has_a_reference():
    """The reference file holds exactly the cases the script defines."""
    assert list(REFERENCE) == list(regen.CASES)


@pytest.mark.parametrize("name", list(regen.CASES))
def test_case_matches_its_reference(tmp_path, name):
    """Rerun the case: the same settings, summary values and dataset digests."""
    want = REFERENCE[name]
    got = regen.run_case(regen.CASES[name], tmp_path / name)
    assert got["settings"] == want["settings"], "the case's settings changed: regenerate"
    moved = {k: (want["summary"].get(k), v) for k, v in got["summary"].items()
             if want["summary"].get(k) != v}
    assert not moved, f"summary values moved (reference, now): {moved}"
    changed = sorted(k for k in set(got["hashes"]) | set(want["hashes"])
                     if got["hashes"].get(k) != want["hashes"].get(k))
    assert not changed, f"results.h5 datasets changed: {changed}"
