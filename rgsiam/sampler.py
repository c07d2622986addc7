"""The order in which one epoch visits the training pairs: seeded, split across ranks, resumable."""

from __future__ import annotations

import math

import torch

__all__ = ["EpochSampler", "epoch_generator"]


def epoch_generator(seed: int, epoch: int) -> torch.Generator:
    """The generator of epoch ``epoch`` of a run seeded with ``seed`` (the shuffle and the loader's base seed)."""
    return torch.Generator().manual_seed(1_000_003 * seed + epoch)


class EpochSampler(torch.utils.data.Sampler):
    """Shuffled indices of one epoch for one rank, without the first ``skip`` (those a resumed run has seen).

    As ``DistributedSampler``: the permutation of ``range(n)`` is seeded by ``(seed, epoch)``, padded with its
    own first indices to a multiple of ``world`` (repeated as often as needed when ``n < world / 2``, so every
    rank gets ``ceil(n / world)`` indices and no rank of a DDP run waits for another's extra step), and rank
    ``r`` takes every ``world``-th index from ``r``.
    """

    def __init__(self, n: int, seed: int, epoch: int, rank: int = 0, world: int = 1, skip: int = 0):
        self.n, self.seed, self.epoch, self.rank, self.world, self.skip = n, seed, epoch, rank, world, skip

    def _indices(self) -> list:
        idx = torch.randperm(self.n, generator=epoch_generator(self.seed, self.epoch)).tolist()
        pad = math.ceil(self.n / self.world) * self.world - self.n
        if idx:  # the permutation repeated, then cut: its own first `pad` indices when pad <= n
            idx += (idx * math.ceil(pad / len(idx)))[:pad]
        return idx[self.rank::self.world][self.skip:]

    def __iter__(self):
        return iter(self._indices())

    def __len__(self) -> int:
        return max(0, math.ceil(self.n / self.world) - self.skip)
