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


@pytest.fixture(scope="session")
def small_family(tmp_path_factory):
    """``(root, [indoor member 0, outdoor member 1])``: two small pretraining-family scenes (48 px wide, 6 frames,
    2 sequences), rendered once for every test module that pretrains on them."""
    from rgsiam.data.family import FamilyScene

    small = dict(width=48, height=36, frames=6, sequences=2, texture_size=64)
    root = tmp_path_factory.mktemp("family")
    members = [FamilyScene("indoor", 0, **small), FamilyScene("outdoor", 1, **dict(small, height=27))]
    for m in members:
        m.ensure(root)
    return root, members
