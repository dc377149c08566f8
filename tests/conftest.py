import os

import pytest
import warp as wp

wp.config.quiet = True
os.environ.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
os.environ.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")


def _devices():
    wp.init()
    names = ["cpu"]
    if wp.is_cuda_available():
        names.append("cuda:0")
    return names


@pytest.fixture(params=_devices())
def device(request):
    return request.param
