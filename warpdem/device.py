"""Warp's start on the device a run asks for, with the output a CPU run has no use for left out.

Warp's native library prints a line on a machine without an NVIDIA driver at ``wp.init()``;
a CPU run needs no driver, so the line is taken out of stderr, and a GPU device asked for on
such a machine is refused with the cause in the one error line.
"""

import sys

from warpdem.config import ConfigError

NO_CUDA_DRIVER = "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"
"""The start of the line Warp's native library prints on a machine without a GPU driver."""


def init_warp(device: str, verbose: bool) -> None:
    """wp.init() for ``device`` ('cpu', 'cuda:0', ...); ConfigError when there is no such
    device here. Warp's own messages only with ``verbose``."""
    import warp as wp

    wp.config.quiet = not verbose
    if not verbose:
        wp.config.log_level = getattr(wp, "LOG_WARNING", 2)
    no_driver = quiet_init(wp)
    if device != "cpu" and device not in [str(d) for d in wp.get_devices()]:
        why = "; no NVIDIA CUDA driver found" if no_driver else ""
        raise ConfigError(f"run.device = {device!r}: no such Warp device here "
                          f"(have {', '.join(str(d) for d in wp.get_devices())}{why})")


def quiet_init(wp) -> bool:
    """wp.init() with the native library's missing-driver line taken out of stderr (a CPU run
    needs no driver; a GPU device asked for is refused naming the cause); every other line is
    passed on. True when that line was printed."""
    import os
    import tempfile

    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        captured.seek(0)
        lines = captured.read().decode(errors="replace").splitlines(keepends=True)
    kept = [line for line in lines if not line.startswith(NO_CUDA_DRIVER)]
    sys.stderr.write("".join(kept))
    return len(kept) < len(lines)


def use_native(device: str, native: str = "auto") -> bool:
    """Whether the native CPU code runs (run.native, warpdem/config.py): on the CPU unless
    'off'. The one place the choice is made; the launchers take its answer."""
    import warp as wp

    return native != "off" and wp.get_device(device).is_cpu
