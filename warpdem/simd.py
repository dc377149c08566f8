"""The C++ shared by the native CPU snippets (warpdem/contact/spring_walk.py,
warpdem/integrate/native.py): four float64 lanes in clang's vector types and the vector
operations written as Warp's vec.h writes them, so each lane rounds as Warp's scalar code
does (Warp's CPU compiler contracts nothing into FMA: docs/design.md).

The C++ lives in files beside the modules that use it (``simd.h`` here, ``*.cpp``);
``native_source`` reads one and fills in its constants. ``native_snippet(body)`` wraps a
snippet's body: the prelude of ``simd.h``, and nothing at all when the module is compiled for
CUDA (the launchers run these kernels on the CPU only).
``require_contiguous`` is the launchers' check of the arrays a snippet indexes as plain
pointers.
"""

from pathlib import Path

_PRELUDE = Path(__file__).with_name("simd.h").read_text()
"""The lane types and operations every snippet with lanes starts with."""



def native_source(path: Path, constants: dict | None = None) -> str:
    """The C++ file ``path`` with each name of ``constants`` replaced by its value (the
    layouts and sizes a snippet is written for, taken from the Python declarations)."""
    text = Path(path).read_text()
    for key in sorted(constants or {}, key=len, reverse=True):
        text = text.replace(key, str(constants[key]))
    return text


def native_snippet(body: str, lanes: bool = True) -> str:
    """A ``wp.func_native`` snippet: the prelude (simd.h, unless ``lanes`` is false: a scalar
    snippet) and ``body`` on the CPU, empty for CUDA."""
    return "#if !defined(__CUDA_ARCH__)\n" + (_PRELUDE if lanes else "") + body + "#endif\n"


def require_contiguous(arrays, what: str) -> None:
    """RuntimeError unless every array is contiguous (a snippet reads ``array.data`` as a
    plain pointer; ``what`` names the snippet)."""
    if not all(a.is_contiguous for a in arrays):
        raise RuntimeError(f"{what} needs contiguous arrays")
