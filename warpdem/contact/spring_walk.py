"""The spring laws' scatter walk on the CPU in native code (a Warp native snippet), four
touching entries at a time in SIMD lanes, and their wall pass (``wall_rows``): the linear law
(warpdem/contact/linear.py) and Hertz-Mindlin (warpdem/contact/hertz_mindlin.py), which share
the springs of warpdem/contact/springs.py and differ only in the normal force and tangent
stiffness of a pair and of a wall.

The C++ is in ``spring_walk.cpp`` and ``spring_walls.cpp`` beside this module; the layouts and
constants it relies on are filled in from the Python declarations at import and checked
there (``LAYOUT``, ``_check_layout``): the history block (its width and the offsets of its
fields), the cell's image packing, the list's size. Warp's CPU code generation never packs
one thread's work across pairs, and SIMD through ``wp.vec4d`` lanes was slower than scalar
code (docs/performance.md "Native walk"), so this walk is written once more in C++ with the
compiler's vector types (``vector_size(32)``: four float64 lanes, AVX2 on x86-64, any other
target split by the compiler; the shared lane operations are in warpdem/simd.py). It gives
the same bits as the Warp scatter kernel of the same law:

- every value is computed with the same IEEE operations in the same order as ``pair`` of
  warpdem/contact/springs.py (a lane does what a scalar would); Warp's CPU compiler does not
  contract a multiply and an add into one FMA, in its kernels or here;
- the lanes are touching entries only, in the stored order: a first pass over the thread's
  entries (four at a time) tests which touch, clears the history of an entry that opened and
  lists the touching ones; the second evaluates the law on the list, four at a time, and adds
  each entry's forces to both particles in list order, so the adds are the row walk's
  (warpdem/contact/kernels.py). A last group's unused lanes repeat its last entry: they
  store that entry's history again and add -0.0, which leaves every value as it was;
- pass 1 also requests (``__builtin_prefetch``) the four partner rows pass 2 reads and adds
  to, and the partner positions, radii and history blocks of the entries 32 ahead, which it
  reads next; a prefetch changes no value;
- the open test is the exact one (the rounded overlap R_a + R_b - |d| > 0); the Warp law's
  early squared-distance test only chooses the branch sooner and implies the same answer;
- in a periodic cell (warpdem/cell.py) the walk does what the cell's Warp kernel does: a
  pair through a face (image code not SAME_IMAGE) adds its offset (k_b - k_a) L to the branch
  vector, b's velocity adds the affine D d, and an owned row's pair through a face adds the
  symmetric part of f_b (x) (k_b - k_a) L to the stress sums in fixed point (integer adds, so
  in any order); on the cell's steps that take the stiffness sums, each owned row's terms
  k_n d_i^4 / |d|^2 are added in the row's order to a per-row array while the entries are
  walked (a row's entries are consecutive, and the CPU runs the threads in order), which
  ``add_stiffness_rows`` of warpdem/contact/kernels.py rounds per row: the sums of the Warp
  row walk ``scatter_rows``. The body is inlined once for each of the three cases and each
  law with its flags constant, so the walled walk holds none of the cell's code and neither
  law's walk tests the law.

The wall pass does what ``scatter_walls`` of warpdem/contact/kernels.py does with the law's
``wall`` (``linear_wall``, ``hertz_wall``), row after row in plain C: the same early test,
the walls 0..5 in order, each touching wall's push added to the row's sum as a whole 3-vector
(its zero components too, which can turn a -0.0 into +0.0 as Warp's vector add does), the
sum added to the force when not zero, and the same rounded integers to the wall sums (faster
than Warp's kernel: docs/performance.md "Native walk").

``tests/test_contact.py`` checks the bits against the Warp kernels, with and without rolling,
twisting and the plastic rolling cap, and ``tests/test_periodic.py`` in a deforming cell with
its sums, on both kinds of the cell's steps, for both laws. Used on the CPU, with walls and
in a cell, unless run.native = 'off'; a GPU and other laws run the Warp kernels.
"""

from pathlib import Path

import warp as wp

from warpdem.cell import IMAGE_BIAS, IMAGE_BITS, IMAGE_MASK, SAME_IMAGE, Cell
from warpdem.contact.kernels import ENTRIES_PER_THREAD
from warpdem.contact.springs import SPRING_HISTORY, SpringHistory
from warpdem.simd import native_snippet, native_source
from warpdem.types import Real, Vec3
from warpdem.walls.layout import WALLS

LAWS = {"linear": 0, "hertz_mindlin": 1}
"""The laws the snippets know, by name: the value of their ``law`` argument."""
LAYOUT = {"HISTORY_WIDTH": 10, "NORMAL_OFFSET": 7, "LIST_SIZE": int(ENTRIES_PER_THREAD) + 4,
          "SAME_IMAGE": int(SAME_IMAGE), "IMAGE_BIAS": int(IMAGE_BIAS),
          "IMAGE_BITS": int(IMAGE_BITS), "IMAGE_MASK": int(IMAGE_MASK), "WALL_COUNT": WALLS}
"""The constants the C++ is written for, filled into it by name."""
HISTORY_OFFSETS = {"shear": (0, 3), "rolling": (3, 6), "twisting": (6, 7),
                   "contact_normal": (7, 10)}
"""The history fields' columns the C++'s loads and stores assume (springs.py SPRING_HISTORY)."""


def _check_layout() -> None:
    """The declarations the C++ is written for are the ones the Python side has."""
    start, found = 0, {}
    for field in SPRING_HISTORY:
        found[field.name] = (start, start + field.width)
        start += field.width
    if (found != HISTORY_OFFSETS or start != LAYOUT["HISTORY_WIDTH"]
            or HISTORY_OFFSETS["contact_normal"][0] != LAYOUT["NORMAL_OFFSET"]
            or SpringHistory._length_ != start):
        raise ImportError(f"spring_walk.cpp is written for the history layout "
                          f"{HISTORY_OFFSETS}, springs.py declares {found}")


def _source(name: str) -> str:
    """The C++ file ``name`` beside this module with the LAYOUT constants filled in."""
    return native_source(Path(__file__).with_name(name), LAYOUT)


_check_layout()
_SNIPPET = native_snippet(
    # the body inlined once per boundary, step kind and law, each with its flags constant
    # (so the walled walk holds none of the cell's code; the flags as runtime tests slowed
    # it: docs/performance.md "Native walk")
    "auto walk = [&](const bool periodic, const bool stiffness, const bool hertz, "
    "const bool sheared) __attribute__((always_inline)) {" + _source("spring_walk.cpp") + "};\n"
    "if (law != 0) {\n"
    "    if (variant == 0) walk(false, false, true, false);\n"
    "    else if (variant == 1) walk(true, false, true, false);\n"
    "    else if (variant == 2) walk(true, true, true, false);\n"
    "    else if (variant == 3) walk(true, false, true, true);\n"
    "    else walk(true, true, true, true);\n"
    "} else {\n"
    "    if (variant == 0) walk(false, false, false, false);\n"
    "    else if (variant == 1) walk(true, false, false, false);\n"
    "    else if (variant == 2) walk(true, true, false, false);\n"
    "    else if (variant == 3) walk(true, false, false, true);\n"
    "    else walk(true, true, false, true);\n"
    "}\n")


@wp.func_native(_SNIPPET)
def walk_entries(k0: int, k1: int, entry_row: wp.array(dtype=wp.int32),
                 partner_row: wp.array(dtype=wp.int32), entry_image: wp.array(dtype=wp.int32),
                 owned_count: int, position: wp.array(dtype=Vec3),
                 velocity: wp.array(dtype=Vec3), angular_velocity: wp.array(dtype=Vec3),
                 radius: wp.array(dtype=Real), history: wp.array(dtype=SpringHistory),
                 force: wp.array(dtype=Vec3), torque: wp.array(dtype=Vec3), law: int,
                 law_a: Real, law_b: Real, tan_friction: Real, rolling_stiffness: Real,
                 rolling_plastic: Real, twisting_stiffness: Real, dt: Real, variant: int,
                 cell_motion: wp.array(dtype=Vec3), stress_units: Real,
                 shear_wanted: wp.array(dtype=wp.int32), cell_sum: wp.array(dtype=wp.int64),
                 row_stiffness: wp.array(dtype=Vec3), row_touching: wp.array(dtype=wp.int32)):
    """Entries [k0, k1) of the list (k1 - k0 <= ENTRIES_PER_THREAD): the forces and torques of
    the spring law ``law`` (LAWS; its constants ``law_a``, ``law_b``: Y and alpha of the linear
    law, E* and G* of Hertz-Mindlin) added to both particles of each touching entry, in the
    stored order, and each entry's history updated; ``variant`` 1 or 2, a periodic cell: each
    entry's image offset, the cell's affine velocity and the face moments of the owned rows'
    pairs in the stress sums; 2, a step that takes the cell's stiffness: each owned row's
    terms and touching pairs added to ``row_stiffness`` and ``row_touching`` (see the module
    notes); 3 and 4: 1 and 2 in a sheared cell (its tilted image offsets and off-diagonal
    affine velocity, warpdem/cell.py). Arrays contiguous."""
    ...


def scatter_entries(params_type, law: str, constants):
    """The law's ``native_scatter`` (warpdem/contact/model.py) for its params struct;
    ``constants(params)`` -> wp.vec2d of its two constants (``walk_entries``' law_a, law_b)."""
    law_id = LAWS[law]

    @wp.func
    def scatter(k0: int, k1: int, entry_row: wp.array(dtype=wp.int32),
                partner_row: wp.array(dtype=wp.int32), entry_image: wp.array(dtype=wp.int32),
                owned_count: int, position: wp.array(dtype=Vec3),
                velocity: wp.array(dtype=Vec3), angular_velocity: wp.array(dtype=Vec3),
                radius: wp.array(dtype=Real), params: params_type, cell: Cell,
                history: wp.array(dtype=SpringHistory), force: wp.array(dtype=Vec3),
                torque: wp.array(dtype=Vec3), cell_sum: wp.array(dtype=wp.int64),
                take_stiffness: int, sheared: int, row_stiffness: wp.array(dtype=Vec3),
                row_touching: wp.array(dtype=wp.int32)):
        s = params.springs
        variant = int(0)
        if take_stiffness == 1:
            variant = 2
        elif cell.periodic == 1:
            variant = 1
        if sheared == 1:
            variant = variant + 2
        c = wp.static(constants)(params)
        walk_entries(k0, k1, entry_row, partner_row, entry_image, owned_count, position,
                     velocity, angular_velocity, radius, history, force, torque,
                     wp.static(law_id), c[0], c[1], s.tan_friction, s.rolling_stiffness,
                     s.rolling_plastic, s.twisting_stiffness, s.dt, variant, cell.motion,
                     cell.stress_units, cell.shear_wanted, cell_sum, row_stiffness,
                     row_touching)

    return scatter


_WALL_SNIPPET = native_snippet(_source("spring_walls.cpp"))


@wp.func_native(_WALL_SNIPPET)
def walls_native(a0: int, a1: int, position: wp.array(dtype=Vec3), radius: wp.array(dtype=Real),
                 law: int, wall_modulus: Real, wall_lo: Vec3, wall_hi: Vec3,
                 force_resolution: Real, stiffness_resolution: Real,
                 force: wp.array(dtype=Vec3), wall_sum: wp.array(dtype=wp.int64)):
    """Rows [a0, a1): the wall forces of the spring law ``law`` (LAWS; ``wall_modulus``: Y of
    the linear law, E*_wall of Hertz-Mindlin) added to each row's force after its pair forces,
    and each touching wall's force, stiffness and contact to the fixed-point sums (see the
    module notes). Arrays contiguous."""
    ...


def wall_rows(params_type, law: str, modulus):
    """The law's ``native_walls`` (warpdem/contact/model.py) for its params struct;
    ``modulus(params)`` -> its wall modulus (``walls_native``' wall_modulus)."""
    law_id = LAWS[law]

    @wp.func
    def walls(a0: int, a1: int, position: wp.array(dtype=Vec3), radius: wp.array(dtype=Real),
              params: params_type, wall_lo: Vec3, wall_hi: Vec3, force_resolution: Real,
              stiffness_resolution: Real, force: wp.array(dtype=Vec3),
              wall_sum: wp.array(dtype=wp.int64)):
        walls_native(a0, a1, position, radius, wp.static(law_id), wp.static(modulus)(params),
                     wall_lo, wall_hi, force_resolution, stiffness_resolution, force, wall_sum)

    return walls
