import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    """The replay ops are latency-bound: one thread is faster and immune to a loaded machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
