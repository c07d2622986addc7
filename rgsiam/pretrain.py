"""Pretraining the compact backbone on the rendered family (:mod:`rgsiam.data.family`): the course's ImageNet.

The paper fine-tunes an ImageNet-initialised ResNet50. Nothing can be downloaded here, so the compact CNN is
first trained on a family of rendered rooms and streets that share no layout and no camera path with the
evaluation scenes, and its backbone weights ship with the package (:mod:`rgsiam.weights`).

Objective: multi-scene pose regression (``objective="pose"``). One backbone, one linear head per family member
predicting that member's camera pose (position normalised per member to zero mean and unit RMS radius, so
rooms and streets weigh alike; orientation as a unit quaternion, sign-invariant). Why this one:

* it is the task the backbone is fine-tuned for (absolute pose from one image) on different worlds, so the
  features it learns are the ones fine-tuning needs: where in a room the camera is and where it looks, from
  walls, floor, furniture and posters seen under perspective;
* the per-member heads keep it from memorising one layout: only the backbone is shared, and it is shipped
  without the heads;
* the alternative, relative pose between two views of one sequence (``objective="relative"``: a shared head on
  the pair's features predicts the translation in the reference camera's frame and the relative rotation) is
  scene-agnostic but is mostly solvable from low-level image motion between nearby frames, which an absolute
  localiser does not need. Both are implemented, so that the choice can be tested: pretrain with
  ``--objective relative --out <file>`` and fine-tune from it with ``benchmarks/regime_sweep.py --init <file>``.

Deterministic: the crops, batches and initial weights come from ``seed`` alone; on one thread the weights are
bit-identical between runs on one machine (tests/test_pretrain.py), not across CPU types. The shipped file's
``provenance`` (in its JSON) says which code made it and what a rerun elsewhere gives.

CLI: ``python -m rgsiam pretrain [--out PATH] [--force] [--threads N] [--steps N] ...`` (:func:`main`). It writes
to ``runs/pretrain/`` by default and never overwrites a file, or the ``.json`` beside it, without ``--force``
(``--out``, the root, the lr and the seed are checked before anything renders or trains): the shipped weights
(``rgsiam/weights/compact_pretrained.pt``, which every cpu/tiny run starts from) change only when asked to, with
``--out rgsiam/weights/compact_pretrained.pt --force`` and the recipe recorded in the JSON beside them.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path

import torch
from torch import Tensor, nn

from .arguments import _nonnegative, _positive
from .checkpoint import atomic_torch_save
from .config import atomic_write_text, check_output_file, check_output_folder
from .features import crop_images, resized_bank
from .geometry import qconj, qhemisphere, qmul, qnormalize, qrotate, quat_distance
from .model import CompactCNN

__all__ = ["pretrain", "main", "FamilyBank", "save_weights", "same_weights", "DEFAULT_OUT", "SHIPPED_OUT"]

DEFAULT_OUT = Path("runs") / "pretrain" / "compact_pretrained.pt"  # relative to the working directory
SHIPPED_OUT = Path(__file__).resolve().parent / "weights" / "compact_pretrained.pt"
OBJECTIVES = ("pose", "relative")


class FamilyBank:
    """Every frame of the family members (both splits of each), resized once and kept as uint8 (the widest
    are cut to the narrowest width, centred, so rooms and streets stack into one tensor).

    ``bank`` ``(N, 3, H, W)``, ``member`` ``(N,)`` member id, ``seq`` ``(N,)`` global sequence id, ``x_norm``
    ``(N, 3)`` positions normalised per member (zero mean, unit RMS radius), ``scale`` ``(M,)`` each member's
    radius in metres, ``q`` ``(N, 4)`` camera-to-world quaternions."""

    def __init__(self, members, resize: int = 72, root=None, progress: bool = False):
        banks, xs, qs, mem, seqs, scales, names = [], [], [], [], [], [], []
        it = members
        if progress:
            from tqdm.auto import tqdm

            it = tqdm(members, desc="render/load family", leave=False)
        for m, scene in enumerate(it):
            parts = [scene.dataset(s, root=root) for s in ("train", "test")]
            x = torch.cat([p.x for p in parts])
            c = x.mean(0)
            r = (x - c).norm(dim=1).pow(2).mean().sqrt().clamp(min=1e-3)
            for p in parts:
                banks.append(resized_bank(p, resize))
                xs.append((p.x - c) / r)
                qs.append(p.q)
                mem += [m] * len(p)
                seqs += [m * 1000 + int(s) for s in p.seq]
            scales.append(float(r))
            names.append(scene.name)
        w = min(b.shape[3] for b in banks)  # streets are wider than rooms: keep the centre w columns of each
        banks = [b[..., (b.shape[3] - w) // 2:(b.shape[3] - w) // 2 + w] for b in banks]
        self.bank, self.x_norm, self.q = torch.cat(banks), torch.cat(xs), torch.cat(qs)
        self.member, self.seq = torch.tensor(mem), torch.tensor(seqs)
        self.scale, self.names = torch.tensor(scales), names

    def __len__(self) -> int:
        return len(self.member)


class _PretrainNet(nn.Module):
    """Backbone plus the objective's heads: one ``Linear(D, 7)`` per member (pose) or a shared MLP on the pair."""

    def __init__(self, n_members: int, objective: str):
        super().__init__()
        self.backbone = CompactCNN()
        d = self.backbone.out_dim
        if objective == "pose":
            self.heads = nn.ModuleList(nn.Linear(d, 7) for _ in range(n_members))
        else:
            self.heads = nn.ModuleList([nn.Sequential(nn.Linear(2 * d, 256), nn.ReLU(inplace=True), nn.Linear(256, 7))])

    def pose(self, feat: Tensor, member: Tensor) -> Tensor:
        w = torch.stack([h.weight for h in self.heads])[member]  # (B, 7, D)
        b = torch.stack([h.bias for h in self.heads])[member]
        return torch.einsum("bkd,bd->bk", w, feat) + b


def _pose_loss(pred: Tensor, x: Tensor, q: Tensor, beta: float) -> Tensor:
    """``mean ||x_hat - x|| + beta * mean d(q_hat, q)`` with the sign-invariant quaternion distance."""
    return (pred[:, :3] - x).norm(dim=1).mean() + beta * quat_distance(qnormalize(pred[:, 3:]), q).mean()


def _pair_partner(data: FamilyBank, idx: Tensor, max_gap: int, g: torch.Generator) -> Tensor:
    """A frame at most ``max_gap`` frames from each ``idx`` in the same sequence (frames are stored in order)."""
    off = torch.randint(1, max_gap + 1, (len(idx),), generator=g) * (torch.randint(0, 2, (len(idx),), generator=g) * 2 - 1)
    j = (idx + off).clamp(0, len(data) - 1)
    bad = data.seq[j] != data.seq[idx]
    j[bad] = (idx[bad] - off[bad]).clamp(0, len(data) - 1)
    return torch.where(data.seq[j] == data.seq[idx], j, idx)


def _step_loss(net: _PretrainNet, data: FamilyBank, idx: Tensor, objective: str, size: int, beta: float,
               max_gap: int, g: torch.Generator) -> Tensor:
    H, W = data.bank.shape[2:]
    if objective == "relative":
        idx = torch.cat((idx, _pair_partner(data, idx, max_gap, g)))
    top = torch.randint(0, H - size + 1, (len(idx),), generator=g)
    left = torch.randint(0, W - size + 1, (len(idx),), generator=g)
    feat = net.backbone(crop_images(data.bank, idx, top, left, size))
    if objective == "pose":
        return _pose_loss(net.pose(feat, data.member[idx]), data.x_norm[idx], data.q[idx], beta)
    a, r = idx.chunk(2)
    fa, fr = feat.chunk(2)
    q_r = data.q[r]
    # in the reference camera's frame, unlike rgsiam.geometry.relative_pose (world frame, eq. e:rel_pos): the
    # family's scenes have unrelated world frames, and a camera-frame target means the same in every one
    x_rel = qrotate(qconj(q_r), data.x_norm[a] - data.x_norm[r])
    q_rel = qhemisphere(qmul(qconj(q_r), data.q[a]))
    return _pose_loss(net.heads[0](torch.cat((fa, fr), 1)), x_rel, q_rel, beta)


def pretrain(members=None, steps: int = 1500, batch_size: int = 64, lr: float = 1e-3, weight_decay: float = 1e-5,
             objective: str = "pose", image_size: int = 64, resize: int = 72, beta: float = 1.0, max_gap: int = 10,
             seed: int = 0, root=None, data: FamilyBank | None = None, progress: bool = True) -> dict:
    """Train a :class:`CompactCNN` on the family; returns ``dict(state_dict, losses, seconds, members, ...)``.

    Args:
        members: family scenes (default :func:`rgsiam.data.family.family` with its defaults); ignored when
            ``data`` (a prebuilt :class:`FamilyBank`) is given.
        steps, batch_size, lr, weight_decay: Adam with a cosine decay of ``lr`` to 0 over ``steps`` steps.
        objective: "pose" (per-member pose heads) or "relative" (pairs at most ``max_gap`` frames apart).
        image_size, resize: random crops of ``image_size`` from frames resized to shorter side ``resize``.
        beta: weight of the orientation distance against the normalised position error.
        seed: initial weights, crops and batches.

    ``state_dict`` is the backbone's alone (a ``CompactCNN`` state dict, BatchNorm statistics included).
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    if steps < 1 or batch_size < 2:
        raise ValueError(f"need steps >= 1 and batch_size >= 2, got {steps}, {batch_size}")
    if not (math.isfinite(lr) and lr > 0) or not (math.isfinite(weight_decay) and weight_decay >= 0):
        raise ValueError(f"need a finite lr > 0 and weight_decay >= 0, got {lr}, {weight_decay}")
    if not 0 <= seed < 2**63 - 1:
        raise ValueError(f"seed must be in [0, 2**63 - 1), got {seed}")
    if data is None:
        from .data.family import family

        data = FamilyBank(members if members is not None else family(), resize, root=root, progress=progress)
    torch.manual_seed(seed)
    net = _PretrainNet(len(data.names), objective)
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 0.5 * (1 + math.cos(math.pi * s / steps)))
    g = torch.Generator().manual_seed(seed + 1)
    bar = range(steps)
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(bar, desc=f"pretrain {objective}", unit="step", dynamic_ncols=True)
    losses, t0 = [], time.perf_counter()
    net.train()
    for step in bar:
        idx = torch.randint(0, len(data), (batch_size // (2 if objective == "relative" else 1),), generator=g)
        loss = _step_loss(net, data, idx, objective, image_size, beta, max_gap, g)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"pretraining loss became {float(loss.detach())} at step {step}; "
                                     f"a smaller --lr than {lr:g} may train")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        if progress and step % 20 == 0:
            bar.set_postfix(loss=f"{sum(losses[-20:]) / len(losses[-20:]):.3f}")
    state = {k: v.detach().clone() for k, v in net.backbone.state_dict().items()}
    return dict(state_dict=state, losses=losses, seconds=time.perf_counter() - t0, members=list(data.names),
                objective=objective, steps=steps, batch_size=batch_size, lr=lr, seed=seed,
                weight_decay=weight_decay, image_size=image_size, resize=resize, beta=beta, max_gap=max_gap)


def save_weights(result: dict, path, recipe: str) -> Path:
    """Write the backbone state dict to ``path`` and ``path.with_suffix('.json')`` with its sha256, the
    ``recipe`` (the exact command), the settings and versions the weights depend on, the family members and
    the final loss.

    The sha256 covers the file's bytes, which include the zip archive's name, the file's stem: the same weights
    saved as another file name have another checksum (compare tensors with :func:`same_weights` then). The
    ``.pt`` is replaced before the ``.json``; a crash between the two leaves a pair that
    :func:`rgsiam.weights.load_shipped` refuses as replaced, never one it accepts."""
    from .data.family import FAMILY_VERSION
    from .data.synthetic import VERSION
    from .data.textures import texture_kinds, texture_sources
    from .weights import sha256_of

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_torch_save(result["state_dict"], path)  # a cut write never leaves a broken file
    n = min(50, len(result["losses"]))
    settings = {k: result[k] for k in ("objective", "steps", "batch_size", "lr", "seed", "weight_decay",
                                       "image_size", "resize", "beta", "max_gap") if k in result}
    kinds = set(texture_kinds(texture_sources()).values())
    meta = dict(sha256=sha256_of(path), recipe=recipe, backbone="compact", **settings,
                members=result["members"], final_loss=round(sum(result["losses"][-n:]) / n, 4),
                torch=torch.__version__, threads=torch.get_num_threads(), seconds=round(result["seconds"], 1),
                family_version=FAMILY_VERSION, render_version=VERSION,
                photographs="procedural stand-ins" if kinds == {"procedural"} else
                "bundled files" if kinds == {"photo"} else "some bundled, some stand-ins")
    atomic_write_text(path.with_suffix(".json"), json.dumps(meta, indent=1) + "\n")
    return path


def same_weights(a, b) -> bool:
    """Whether the state dicts in files ``a`` and ``b`` hold the same keys and bit-identical tensors (what a
    rerun of the recipe into another file name reproduces, when the sha256 cannot agree)."""
    sa, sb = (torch.load(p, map_location="cpu", weights_only=True) for p in (a, b))
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """The ``pretrain`` command's arguments, added to ``parser`` (the CLI's subparser) or to a new parser."""
    p = parser or argparse.ArgumentParser(prog="python -m rgsiam pretrain", description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(DEFAULT_OUT),
                   help=f"weights file (default {DEFAULT_OUT}; a .json with its checksum goes beside it)")
    p.add_argument("--force", action="store_true",
                   help=f"overwrite an existing --out (needed to replace the shipped {SHIPPED_OUT.name})")
    p.add_argument("--threads", type=_positive, default=None, help="torch threads (1 gives bit-identical weights)")
    p.add_argument("--steps", type=_positive, default=1500, help="optimiser steps (default 1500, the shipped "
                   "weights' recipe)")
    p.add_argument("--batch-size", type=int, default=64, help="images a step (default 64; half as many pairs "
                   "with --objective relative)")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam's starting lr, cosine to 0 (default 1e-3)")
    p.add_argument("--objective", choices=OBJECTIVES, default="pose", help="what the backbone learns (default pose)")
    p.add_argument("--indoor", type=_nonnegative, default=6, help="indoor family members (default 6)")
    p.add_argument("--outdoor", type=_nonnegative, default=2, help="outdoor family members (default 2)")
    p.add_argument("--seed", type=int, default=0, help="the run's seed (default 0)")
    p.add_argument("--root", default=None, help="where family scenes are rendered (default: the synthetic root)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv=None) -> Path:
    """``python -m rgsiam pretrain``: pretrain and write the weights with their recipe and checksum."""
    args = build_parser().parse_args(argv)
    return run(args, argv)


def _check_out(out: Path, force: bool) -> Path:
    """``--out`` checked before the pretraining: a weights file (not ``.json``, which is the checksum record's
    name) that can be written (:func:`rgsiam.config.check_output_file`); neither it nor its ``.json`` is
    overwritten without ``force``."""
    if out.suffix == ".json":
        raise ValueError(f"--out {out}: the weights file cannot end in .json (its checksum record "
                         f"{out.name} would replace it); use a .pt name")
    check_output_file(out, "--out")  # a folder, a file in the way, an unwritable place
    taken = [p for p in (out, out.with_suffix(".json")) if p.exists()]
    if taken and not force:
        shipped = " (the shipped weights every cpu/tiny run starts from)" if out.resolve() == SHIPPED_OUT else ""
        raise ValueError(f"{' and '.join(map(str, taken))} exist{'s' if len(taken) == 1 else ''}{shipped}: pass "
                         "--force to overwrite, or another --out")
    return out


def run(args: argparse.Namespace, argv=None) -> Path:
    """Run the pretraining an argparse ``Namespace`` of :func:`build_parser` describes (for the CLI)."""
    from .data.family import family

    out = _check_out(Path(args.out), args.force)
    if args.root is not None:
        check_output_folder(args.root, "--root")
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    res = pretrain(family(args.indoor, args.outdoor), steps=args.steps, batch_size=args.batch_size, lr=args.lr,
                   objective=args.objective, seed=args.seed, root=args.root, progress=not args.no_progress)
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["pretrain"]:  # called from `python -m rgsiam pretrain ...`
        argv = argv[1:]
    recipe = shlex.join(["python", "-m", "rgsiam", "pretrain", *argv])
    out = save_weights(res, out, recipe)
    print(f"wrote {out} ({res['seconds']:.0f} s, final loss {sum(res['losses'][-50:]) / min(50, len(res['losses'])):.3f})")
    return out


if __name__ == "__main__":
    main()
