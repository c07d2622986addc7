"""Capture and restore the random number generators a training run draws from (torch CPU/CUDA, numpy, Python).

A resumed run must redraw exactly the numbers the uninterrupted run would have drawn (crops, pair choices,
dropout), so a checkpoint stores all four states. :func:`rng_raw` is cheap enough to call after every step;
:func:`rng_state` turns such a snapshot into plain types that ``torch.load(weights_only=True)`` accepts.

The checkpoint holds rank 0's states only. So that the other ranks of a DDP run neither repeat rank 0's crops
and dropout masks nor need their states gathered (a Ctrl-C reaches the ranks at different moments, where no
collective call is safe), each rank ``r > 0`` reseeds before every step from ``(seed, r, step)`` alone
(:func:`reseed_rank`): a resumed run with ``num_workers=0`` redraws its numbers exactly (loader workers are seeded
once per epoch, from the step the epoch's loader starts at), and rank 0, the only rank of a single-process run,
keeps the run's one seeded stream.
"""

from __future__ import annotations

import random

import numpy as np
import torch

__all__ = ["rng_raw", "rng_state", "set_rng_state", "seed_everything", "rank_seed", "reseed_rank"]


def seed_everything(seed: int) -> None:
    """Seed Python's ``random``, numpy's global generator and torch (CPU and every CUDA device)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def rank_seed(seed: int, rank: int, step: int) -> int:
    """The seed of rank ``rank``'s draws at optimiser step ``step`` of a run seeded with ``seed``: a hash of the
    three (numpy's ``SeedSequence``), in ``[0, 2**32)``, so no two ranks or steps share a stream."""
    return int(np.random.SeedSequence([seed, rank, step]).generate_state(1)[0])


def reseed_rank(seed: int, rank: int, step: int) -> None:
    """Seed every generator from :func:`rank_seed` on a rank ``> 0`` of a DDP run, before step ``step`` draws its
    crops and dropout masks; on rank 0 do nothing (it keeps the run's stream, the one checkpoints store)."""
    if rank > 0:
        seed_everything(rank_seed(seed, rank, step))


def rng_raw() -> tuple:
    """``(torch, cuda, numpy, python)`` states as the libraries return them (no conversion: cheap)."""
    cuda = torch.cuda.get_rng_state_all() if torch.cuda.is_available() else []
    return torch.get_rng_state(), cuda, np.random.get_state(), random.getstate()


def rng_state(raw: tuple | None = None) -> dict:
    """The states now, or those of ``raw`` (from :func:`rng_raw`), as tensors, numbers, strings and lists."""
    t, cuda, np_state, py = raw if raw is not None else rng_raw()
    return {
        "torch": t,
        "cuda": list(cuda),
        "numpy": [np_state[0], torch.from_numpy(np_state[1].astype(np.int64)), int(np_state[2]), int(np_state[3]),
                  float(np_state[4])],
        "python": [py[0], list(py[1]), py[2]],
    }


def set_rng_state(s: dict) -> None:
    """Restore a state written by :func:`rng_state` (CUDA states only on a machine with as many GPUs)."""
    torch.set_rng_state(s["torch"])
    if s.get("cuda") and torch.cuda.is_available() and len(s["cuda"]) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(s["cuda"])
    n = s["numpy"]
    np.random.set_state((n[0], n[1].numpy().astype(np.uint32), n[2], n[3], n[4]))
    p = s["python"]
    random.setstate((p[0], tuple(p[1]), p[2]))
