"""Write tests/data/reference_results.json: what each reference case gives with this version.

Each case is a ``triax`` command (tiny preset in every test mode, both contact laws, walls and
the periodic cell; the quick preset's compression). For each it keeps the summary's values
(those that do not measure time) and a sha256 of every dataset of results.h5 (series and final
state), so ``tests/test_reference_results.py`` notices any change of a result to the bit. A
change that moves a result regenerates this file in the same commit and says why, with the
size of the change (docs/validation.md "Reference results").

    .venv/bin/python scripts/regen_reference.py            # every case
    .venv/bin/python scripts/regen_reference.py tiny-cyclic  # one case
"""

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = ROOT / "tests" / "data" / "reference_results.json"
SHORT = ["--set", "test.axial_strain=0.02"]
HERTZ = ["--set", "material.contact_law='hertz_mindlin'", "--set", "prepare.max_multiplier=1.001",
         "--set", "prepare.final_max_multiplier=1.0002"]
UNDRAINED = ["--set", "test.drainage='undrained'"]
CASES = {
    "tiny-compression": ["--preset", "tiny", *SHORT],
    "tiny-extension": ["--preset", "tiny", *SHORT, "--set", "test.mode='extension'"],
    "tiny-undrained": ["--preset", "tiny", *SHORT, *UNDRAINED],
    "tiny-cyclic": ["--preset", "tiny", "--set", "test.mode='cyclic'", "--set",
                    "test.cyclic_amplitude=0.002", "--set", "test.cycles=2"],
    "tiny-cyclic-undrained-stress": [
        "--preset", "tiny", "--set", "test.mode='cyclic'", *UNDRAINED, "--set",
        "test.cyclic_control='stress'", "--set", "test.cyclic_amplitude=2e4", "--set",
        "test.cycles=2"],
    "tiny-oedometer": ["--preset", "tiny", "--set", "test.mode='oedometer'", "--set",
                       "test.axial_stress_max=4e5"],
    "tiny-true-triaxial": ["--preset", "tiny", *SHORT, "--set", "test.mode='true_triaxial'",
                           "--set", "test.b_value=0.5"],
    "tiny-constant-p": ["--preset", "tiny", *SHORT, "--set", "test.mode='constant_p'"],
    "tiny-stages": ["--preset", "tiny", "--set", "test.mode='stages'", "--set",
                    'test.stages=["x=stress:1e5 y=stress:1e5 z=rate:400.0 '
                    'until=axial_strain:0.01", "z=rate:-400.0 until=axial_strain:0.005", '
                    '"x=fixed y=fixed z=rate:400.0 until=steps:2000"]'],
    "tiny-hertz-compression": ["--preset", "tiny", *SHORT, *HERTZ],
    "tiny-periodic-compression": ["--preset", "tiny", *SHORT, "--set",
                                  "sample.boundary='periodic'"],
    "tiny-periodic-undrained": ["--preset", "tiny", *SHORT, *UNDRAINED, "--set",
                                "sample.boundary='periodic'"],
    "quick-compression": ["--preset", "quick"],
}
"""Case name -> triax settings."""
TIMED = {"wall_time_s", "network_seconds", "particle_steps_per_second"}
"""Summary keys that measure the machine, not the result."""


def digest(values: np.ndarray) -> str:
    """sha256 of an array's dtype, shape and bytes."""
    values = np.ascontiguousarray(values)
    header = f"{values.dtype.str}{values.shape}".encode()
    return hashlib.sha256(header + values.tobytes()).hexdigest()


def run_case(settings: list[str], directory: Path) -> dict:
    """Run one case into ``directory``; its summary values and dataset digests."""
    import h5py

    command = [sys.executable, "-m", "warpdem", "triax", *settings, "--output-dir",
               str(directory)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=900)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} exited {done.returncode}: {done.stderr[-2000:]}")
    summary = json.loads((directory / "summary.json").read_text())
    hashes = {}
    with h5py.File(directory / "results.h5") as f:
        f.visititems(lambda name, item: hashes.__setitem__(name, digest(item[()]))
                     if isinstance(item, h5py.Dataset) else None)
    return {"settings": settings,
            "summary": {k: v for k, v in summary.items() if k not in TIMED},
            "hashes": dict(sorted(hashes.items()))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", help=f"some of {', '.join(CASES)} (default all)")
    args = parser.parse_args()
    unknown = [c for c in args.cases if c not in CASES]
    if unknown:
        parser.error(f"unknown case(s) {', '.join(unknown)}")
    reference = json.loads(REFERENCE.read_text()) if REFERENCE.is_file() else {}
    with tempfile.TemporaryDirectory() as scratch:
        for name in args.cases or CASES:
            reference[name] = run_case(CASES[name], Path(scratch) / name)
            print(f"{name}: {len(reference[name]['hashes'])} datasets", flush=True)
    REFERENCE.parent.mkdir(exist_ok=True)
    REFERENCE.write_text(json.dumps({k: reference[k] for k in CASES if k in reference},
                                    indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
