"""Shared fixtures: every device test runs on the CPU, and on CUDA where a GPU is present."""

import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING
wp.init()

DEVICES = ["cpu"] + [str(d) for d in wp.get_cuda_devices()[:1]]
ALL_DEVICES = ["cpu", "cuda:0"]


@pytest.fixture(params=ALL_DEVICES)
def device(request):
    """'cpu' always; 'cuda:0' skipped cleanly where there is no GPU."""
    if request.param not in DEVICES:
        pytest.skip("no CUDA device")
    return request.param
