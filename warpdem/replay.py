"""A fixed sequence of device operations that a step repeats, replayed in one call.

``Replay(device, operations)`` takes recorded launches (``wp.launch(..., record_cmd=True)``)
and arrays to zero, in order. On the CPU they are captured once into a Warp CPU graph
(``wp.ScopedCapture``; capturing runs nothing) and ``launch()`` replays the graph: one Python
call instead of one per operation, each of which costs a few microseconds of argument packing
(docs/performance.md "Launch overhead"). The operations and their order are the same either
way, so are the bits. Elsewhere (CUDA) the operations run one by one, as recorded launches.
A Replay reads its arrays' memory at each launch; what it holds fixed is what a recorded launch
holds fixed (the arrays themselves, the launch size, the scalar arguments), so it is made again
whenever they change (warpdem/simulation.py ``_record``).
"""

import warp as wp


class Replay:
    """``operations`` (recorded ``wp.Launch`` objects, or ``wp.array`` to zero) run in order
    by ``launch()``; one captured graph on the CPU."""

    def __init__(self, device, operations: list):
        self.operations = list(operations)
        self.graph = None
        if wp.get_device(device).is_cpu:
            with wp.ScopedCapture(device=device) as capture:
                self._run()
            self.graph = capture.graph

    @property
    def launches(self) -> list:
        """The recorded launches among the operations, in order."""
        return [op for op in self.operations if not isinstance(op, wp.array)]

    def _run(self) -> None:
        for operation in self.operations:
            if isinstance(operation, wp.array):
                operation.zero_()
            else:
                operation.launch()

    def launch(self) -> None:
        """Run the operations once."""
        if self.graph is not None:
            wp.capture_launch(self.graph)
        else:
            self._run()


class LaunchCache:
    """What ``make()`` returns (recorded launches, Replays), kept while ``key`` stays the same:
    the arrays, row counts and constants the recording holds fixed."""

    def __init__(self):
        self._key = None
        self._value = None

    def get(self, key: tuple, make):
        """The value recorded for ``key``, made anew when the key changed."""
        if self._value is None or self._key != key:
            self._value = make()
            self._key = key
        return self._value
