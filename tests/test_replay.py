"""Replay (warpdem/replay.py) and the halo's native copies (warpdem/parallel/kernels.py)."""

import numpy as np
import warp as wp

from warpdem.parallel.kernels import pack_halo, record_pack, record_unpack, unpack_halo
from warpdem.replay import Replay
from warpdem.types import Real, Vec3


@wp.kernel(enable_backward=False)
def double_and_add(value: wp.array(dtype=Real), add: Real):
    value[0] = Real(2.0) * value[0] + add


def test_a_replay_runs_its_operations_in_order_and_capturing_runs_none():
    """[zero, x -> 2x + 1, x -> 2x + 3] from any start gives (2 * 1) + 3 = 5 at every launch
    (in another order: 3 or 7, or no reset: growing); building the Replay changes nothing."""
    value = wp.array([11.0], dtype=Real, device="cpu")
    replay = Replay("cpu", [value] + [
        wp.launch(double_and_add, dim=1, inputs=[value, Real(add)], device="cpu",
                  record_cmd=True) for add in (1.0, 3.0)])
    assert replay.graph is not None, "a CPU replay is a captured graph"
    assert value.numpy()[0] == 11.0, "capturing ran an operation"
    assert len(replay.launches) == 2
    for _ in range(2):
        replay.launch()
        assert value.numpy()[0] == 5.0


def test_native_pack_and_unpack_copy_the_warp_kernels_bits():
    """Rows packed by the native loop equal pack_halo's bit for bit (random doubles over 600
    decades, subnormals among them), and unpacking them into the rows from ``first`` writes
    exactly those rows, as unpack_halo does."""
    rng = np.random.default_rng(7)
    rows_total, sent, first = 700, 233, 400
    fields = [rng.standard_normal((rows_total, 3))
              * 10.0 ** rng.integers(-310, 300, (rows_total, 3)) for _ in range(3)]
    forward = [wp.array(f, dtype=Vec3, device="cpu") for f in fields]
    rows = wp.array(rng.choice(first, sent, replace=False).astype(np.int32), dtype=wp.int32,
                    device="cpu")
    native, warp = (wp.zeros((sent, 9), dtype=Real, device="cpu") for _ in range(2))
    record_pack(rows, forward, native, True).launch()
    wp.launch(pack_halo, dim=sent, inputs=[rows, *forward], outputs=[warp], device="cpu")
    assert np.array_equal(native.numpy().view(np.uint64), warp.numpy().view(np.uint64))

    targets = [[wp.array(f, dtype=Vec3, device="cpu") for f in fields] for _ in range(2)]
    record_unpack(native, first, targets[0], True).launch()
    wp.launch(unpack_halo, dim=sent, inputs=[warp, first], outputs=targets[1], device="cpu")
    for a, b, original in zip(*targets, fields):
        a, b = a.numpy(), b.numpy()
        assert np.array_equal(a.view(np.uint64), b.view(np.uint64))
        changed = np.nonzero(np.any(a != original, axis=1))[0]
        assert changed.min() >= first and changed.max() < first + sent
