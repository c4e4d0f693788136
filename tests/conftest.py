"""Shared fixtures."""

import os

import pytest
import torch

if os.environ.get("PYTEST_XDIST_WORKER"):
    # `make test` runs one pytest-xdist worker per core: one intra-op thread each, so the workers do
    # not fight over the cores.
    torch.set_num_threads(1)


@pytest.fixture
def one_torch_thread():
    """Small networks on a shared 2-core machine: one intra-op thread is faster and steadier.
    Test modules opt in with ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
