"""Shared fixtures of the co-design tests (``paper_design`` is the root conftest's)."""
import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    # the machine is shared; small batches gain nothing from more threads
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
