"""Shared test settings: deterministic seeds and a fixed thread count (results change in the 4th decimal with
the number of threads)."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(min(2, os.cpu_count() or 1))


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    yield


@pytest.fixture(autouse=True)
def _restore_threads():
    """Give torch's global thread count back after each test: a test (or the CLI, pretrain.run, a benchmark's
    run) that sets it would otherwise change the results of every later test, which then depend on the order."""
    before = torch.get_num_threads()
    yield
    if torch.get_num_threads() != before:
        torch.set_num_threads(before)
