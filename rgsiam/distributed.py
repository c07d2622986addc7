"""Multi-process training helpers (``torchrun --nproc_per_node=N -m rgsiam train ...``).

With ``WORLD_SIZE`` > 1 in the environment, :func:`setup` joins the process group (NCCL on CUDA, gloo on the
CPU); every other helper is a no-op for a single process, so the training loop calls them unconditionally.
"""

from __future__ import annotations

import math
import os

import torch

from .runtime import resolve_device

__all__ = ["setup", "teardown", "all_finite", "broadcast", "has_unused_parameters"]


def setup(device_name: str) -> tuple[int, int, torch.device, bool]:
    """Join the process group when launched by torchrun. Returns ``(rank, world, device, owned)``; ``owned``
    says that this call created the group, so :func:`teardown` must destroy it."""
    import torch.distributed as dist

    world = int(os.environ.get("WORLD_SIZE", "1"))
    device = resolve_device(device_name)
    if world <= 1:
        return 0, 1, device, False
    owned = False
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
        owned = True
    if device.type == "cuda":
        local = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local)
        device = torch.device("cuda", local)
    return dist.get_rank(), dist.get_world_size(), device, owned


def teardown(owned: bool) -> None:
    """Destroy the process group if :func:`setup` created it."""
    if owned:
        import torch.distributed as dist

        dist.destroy_process_group()


def all_finite(value: float, world: int, device: torch.device | str = "cpu") -> bool:
    """Whether the loss ``value`` (a float, already on the host) is finite on every rank: no device work with
    one rank; with world > 1 one all-reduce of a flag on ``device`` (and its host sync)."""
    ok = math.isfinite(value)
    if world <= 1:
        return ok
    import torch.distributed as dist

    flag = torch.tensor([float(ok)], device=device)
    dist.all_reduce(flag, op=dist.ReduceOp.MIN)
    return bool(flag.item() > 0)


def broadcast(obj, world: int):
    """Rank 0's ``obj`` on every rank (a picklable object, e.g. the evaluation summary)."""
    if world <= 1:
        return obj
    import torch.distributed as dist

    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]


def has_unused_parameters(terms: tuple[str, ...]) -> bool:
    """Whether some parameters get no gradient with these loss ``terms`` (DDP must then look for them): the RPRU
    without R; the GPRU with R alone (neither G nor C uses the global poses; M acts on backbone features)."""
    return "R" not in terms or not {"G", "C"} & set(terms)
