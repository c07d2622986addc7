"""Where and how a run computes: the device, bf16 autocast and the channels_last memory format.

``"auto"`` picks what pays on this machine (``docs/design.md``, Runtime; the timings behind the choices are in
``results/bench.md``); an explicit value is obeyed or refused with a one-line ``ValueError``.
"""

from __future__ import annotations

import os
import platform

import torch

__all__ = ["resolve_device", "resolve_amp", "resolve_channels_last", "cpu_has_native_bf16", "cpu_info", "usable_cores",
           "to_device"]


def _mps_available() -> bool:
    return getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available()


def resolve_device(name: str = "auto") -> torch.device:
    """``"auto"``: CUDA, then Apple MPS, then CPU. Anything else is passed to ``torch.device`` and checked: only
    ``cpu``, ``cuda[:N]`` and ``mps`` are taken (autocast and the trainer know no others).

    Raises ``ValueError`` for an unknown name or a device this machine does not have.
    """
    if name == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        return torch.device("mps") if _mps_available() else torch.device("cpu")
    try:
        dev = torch.device(name)
    except RuntimeError:  # torch's message lists every device type it knows, most of them not ours
        raise ValueError(f"unknown device {name!r}: rgsiam runs on auto, cpu, cuda, cuda:N or mps") from None
    if dev.type not in ("cpu", "cuda", "mps") or (dev.type == "cpu" and dev.index not in (None, 0)):
        raise ValueError(f"device {name!r}: rgsiam runs on cpu, cuda[:N] or mps")
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} requested but CUDA is not available here")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        n = torch.cuda.device_count()
        raise ValueError(f"device {name!r} requested but this machine has {n} CUDA device(s): cuda:0 to cuda:{n - 1}")
    if dev.type == "mps" and not _mps_available():
        raise ValueError(f"device {name!r} requested but MPS is not available here")
    return dev


def cpu_info() -> dict:
    """``{"model": "Intel(R) Xeon(R) ...", "flags": {"avx2", ...}}`` from ``/proc/cpuinfo`` (Linux); elsewhere
    the model is ``platform.processor()`` (or the machine type) and the flags are empty."""
    model, flags = None, set()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() == "model name" and model is None:
                    model = value.strip()
                elif key.strip() == "flags" and not flags:
                    flags = set(value.split())
    except OSError:
        pass
    return {"model": model or platform.processor() or platform.machine(), "flags": flags}


def usable_cores() -> int:
    """CPU cores this process may run on: the affinity mask where the OS has one (a container or ``taskset`` may
    allow fewer than ``os.cpu_count()`` reports), else ``os.cpu_count()``."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def cpu_has_native_bf16() -> bool:
    """True when the CPU computes bf16 in hardware (AVX512-BF16 or AMX), where oneDNN's bf16 kernels pay."""
    try:
        return (bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
                and cpu_info()["flags"] & {"avx512_bf16", "amx_bf16"} != set())
    except Exception:
        return False


def _cuda_bf16(device: torch.device, including_emulation: bool) -> bool:
    """Whether the GPU ``device`` (not the current one, on a machine of mixed GPUs) runs bf16."""
    if device.index is None:
        return torch.cuda.is_bf16_supported(including_emulation=including_emulation)
    with torch.cuda.device(device):
        return torch.cuda.is_bf16_supported(including_emulation=including_emulation)


def resolve_amp(amp: str, device: torch.device) -> bool:
    """Whether to train under bf16 autocast: ``"bf16"`` yes, ``"off"`` no, ``"auto"`` where bf16 is native.

    ``"auto"`` is on for a CUDA GPU with native bf16 (Ampere and later; older GPUs emulate it, slower than
    float32) and for a CPU with AVX512-BF16/AMX; off on other CPUs (emulated bf16 is slower) and on MPS.
    ``"bf16"`` on a CUDA GPU that cannot run bf16 at all, not even emulated, raises a one-line ``ValueError``
    here (the trainer asks when it places the model), rather than autocast's traceback inside the first step.
    """
    if amp == "off":
        return False
    if amp == "bf16":
        if device.type == "cuda" and not _cuda_bf16(device, including_emulation=True):
            raise ValueError(f"--amp bf16 requested but {device} cannot run bfloat16; use --amp off (or auto)")
        return True
    if device.type == "cuda":
        return _cuda_bf16(device, including_emulation=False)
    if device.type == "cpu":
        return cpu_has_native_bf16()
    return False


def resolve_channels_last(channels_last: bool | None, device: torch.device, use_amp: bool) -> bool:
    """``None`` (auto): NHWC on CUDA, and on the CPU together with bf16; NCHW on the CPU in float32, which keeps
    the arithmetic of the float32 CPU runs behind the committed records and notebooks (``docs/design.md``,
    Runtime; the timings are in ``benchmarks/memory_format.md``). ``True``/``False`` are obeyed."""
    if channels_last is not None:
        return bool(channels_last)
    return device.type == "cuda" or (device.type == "cpu" and use_amp)


def to_device(batch: dict, device: torch.device, channels_last: bool) -> dict:
    """The batch's tensors on ``device``; image batches ``(B, 3, H, W)`` in NHWC memory with ``channels_last``.
    Other values (paths, indices as lists) pass through."""
    out = {}
    for k, v in batch.items():
        if isinstance(v, torch.Tensor):
            v = v.to(device, non_blocking=True)
            if channels_last and v.dim() == 4:
                v = v.contiguous(memory_format=torch.channels_last)
        out[k] = v
    return out
