"""The fine-tuning regime, measured on a held-out validation sequence: initialisation, frozen stages with cached
features, the lr schedule and the length (issue 12, parts 3 and 4).

    python benchmarks/regime_sweep.py --name G-pre-f3 --init pretrained --freeze 3 --crops 8 --epochs 60
    python benchmarks/regime_sweep.py --name G-scratch --init scratch --freeze 0 --epochs 20

One run: the ``cpu`` preset's scene, data, model, loss and optimiser (rgsiam.train's build_* functions), one
training sequence (``--val-seq``, default 5) held out as validation, every choice made on it. With ``--freeze
k`` the first k blocks of the compact CNN are frozen and, with ``--crops K``, their outputs are cached for K
fixed crops per image (rgsiam.features); without a cache, images go through the whole network. The test split
is evaluated once, after the last epoch (``--test``). Writes ``<out>/<name>.json`` (curves, medians, the MDLoss
hinge statistics, seconds, load averages).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from rgsiam import evaluate as E  # noqa: E402
from rgsiam.config import Config  # noqa: E402
from rgsiam.data import PairDataset, SyntheticScene, small_transforms  # noqa: E402
from rgsiam.features import CropFeatureCache, FrozenStem, pair_forward  # noqa: E402
from rgsiam.geometry import quat_distance, relative_pose  # noqa: E402
from rgsiam.train import build_loss, build_model, build_optimizer  # noqa: E402


class Subset:
    """The frames of a pose dataset whose sequence is (``keep=True``) or is not in ``seqs``; items keep the
    dataset's transform, ``index`` is renumbered."""

    def __init__(self, base, seqs, keep: bool):
        self.base = base
        self.ids = [i for i, s in enumerate(base.seq) if (s in seqs) == keep]
        if not self.ids:
            raise ValueError(f"no frames left for sequences {seqs} (keep={keep})")
        t = torch.tensor(self.ids)
        self.x, self.q = base.x[t], base.q[t]
        self.seq, self.frame = [base.seq[i] for i in self.ids], [base.frame[i] for i in self.ids]

    def __len__(self):
        return len(self.ids)

    def image(self, i):
        return self.base.image(self.ids[i])

    def __getitem__(self, i):
        item = dict(self.base[self.ids[i]])
        item["index"] = i
        return item


def hinge_stats(f, f_ref, x, q, x_ref, q_ref, alpha):
    """Per pair: feature distance d, margin d_x + alpha d_q, and alpha* = (d - d_x) / d_q (the hinge acts for
    alpha > alpha*)."""
    d = (f - f_ref).norm(dim=1)
    dx, dq = (x - x_ref).norm(dim=1), quat_distance(q, q_ref)
    return d, dx + alpha * dq, (d - dx) / dq.clamp(min=1e-9)


def build(a):
    cfg = Config.preset("cpu", scene=a.scene, terms=a.terms, lr=a.lr, alpha=a.alpha, seed=a.seed,
                        pretrained=a.init == "pretrained")
    scene = SyntheticScene(kind=cfg.scene, size=cfg.scene_size)
    t_train, t_test = (small_transforms(cfg.image_size, t, resize=cfg.resize) for t in (True, False))
    tr_aug = scene.dataset("train", transform=t_train, cache=True)
    tr_eval = scene.dataset("train", transform=t_test, cache=True)
    test = scene.dataset("test", transform=t_test, cache=True)
    val_seqs = {a.val_seq}
    return cfg, Subset(tr_aug, val_seqs, False), Subset(tr_eval, val_seqs, False), Subset(tr_eval, val_seqs, True), test


def lr_factor(schedule: str, step: int, total: int, warmup: int) -> float:
    if step < warmup:
        return (step + 1) / warmup
    if schedule == "cosine":
        return 0.5 * (1 + math.cos(math.pi * (step - warmup) / max(1, total - warmup)))
    if schedule == "step":
        return 0.1 ** int(3 * (step - warmup) / max(1, total - warmup))
    return 1.0


def train(a):
    torch.manual_seed(a.seed)
    cfg, train_aug, train_eval, val, test = build(a)
    t0, c0 = time.perf_counter(), time.process_time()
    model, loss_fn = build_model(cfg), build_loss(cfg)
    if a.init not in ("scratch", "pretrained"):
        model.backbone.load_state_dict(torch.load(a.init, map_location="cpu", weights_only=True))
    stem = FrozenStem(model.backbone, a.freeze)
    opt = build_optimizer(cfg, model, loss_fn)
    pairs = PairDataset(train_aug, strategy=cfg.pairs, seed=cfg.seed)
    cache = CropFeatureCache(train_eval, stem, crops=a.crops, size=cfg.image_size, resize=cfg.resize,
                             seed=a.seed) if a.crops > 0 else None
    t_cache = time.perf_counter() - t0
    n, B = len(pairs), cfg.batch_size
    spe = math.ceil(n / B)
    total = spe * a.epochs
    g = torch.Generator().manual_seed(a.seed + 7)
    hist, curve, step, t_train, c_train = [], [], 0, 0.0, 0.0
    from tqdm.auto import tqdm

    bar = tqdm(total=total, desc=a.name, unit="step", dynamic_ncols=True, disable=a.quiet)
    for ep in range(1, a.epochs + 1):
        ts, cs = time.perf_counter(), time.process_time()
        stem.train(model)
        perm = torch.randperm(n, generator=g)
        for b0 in range(0, n, B):
            idx = perm[b0:b0 + B]
            ref = pairs.ref_index[idx]
            for grp in opt.param_groups:
                grp["lr"] = a.lr * lr_factor(a.schedule, step, total, a.warmup)
            if cache is not None:
                out = pair_forward(model, stem, cache.sample(idx, g), cache.sample(ref, g))
            else:
                imgs = torch.stack([train_aug[int(i)]["image"] for i in torch.cat((idx, ref))])
                out = model(*imgs.chunk(2))
            x, q, xr, qr = train_aug.x[idx], train_aug.q[idx], train_aug.x[ref], train_aug.q[ref]
            x_rel, q_rel = relative_pose(x, q, xr, qr)
            batch = dict(x=x, q=q, x_ref=xr, q_ref=qr, x_rel=x_rel, q_rel=q_rel)
            loss, parts = loss_fn(out, batch)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            with torch.no_grad():
                d, margin, _ = hinge_stats(out.cur.feat, out.ref.feat, x, q, xr, qr, cfg.alpha)
                act = (margin > d).float()
            hist.append(dict(step=step, total=parts["total"], hinge_any=bool(act.max() > 0), hinge_share=float(act.mean()),
                             L_metric=parts.get("L_metric", 0.0), d=float(d.mean()), margin=float(margin.mean())))
            step += 1
            bar.update(1)
        t_train += time.perf_counter() - ts
        c_train += time.process_time() - cs
        if ep % a.eval_every == 0 or ep == a.epochs:
            ev = E.evaluate(model, val, batch_size=256)
            curve.append(dict(epoch=ep, step=step, val_pos=ev["median_pos"], val_rot=ev["median_rot"],
                              seconds=round(t_train, 1)))
            bar.set_postfix(val=f"{ev['median_pos']:.3f}m")
    bar.close()
    model.eval()
    res = dict(args=vars(a), train_seconds=round(t_train, 1), train_cpu_seconds=round(c_train, 1), cache_seconds=round(t_cache, 1), steps=step,
               n_train=n, n_val=len(val), curve=curve, load_start=a.load_start, load_end=list(os.getloadavg()),
               threads=torch.get_num_threads())
    for name, ds in (("train", train_eval), ("val", val)) + ((("test", test),) if a.test else ()):
        ev = E.evaluate(model, ds, batch_size=256)
        res[name] = dict(median_pos=ev["median_pos"], median_rot=ev["median_rot"])
    res["hinge_any_share"] = sum(h["hinge_any"] for h in hist) / len(hist)
    res["hinge_pair_share"] = sum(h["hinge_share"] for h in hist) / len(hist)
    res["hinge_last_epoch_any"] = sum(h["hinge_any"] for h in hist[-spe:]) / spe
    res["alpha_star"] = alpha_star(model, stem, cache, train_eval, pairs, cfg.alpha) if cache is not None else None
    res["total_seconds"] = round(time.perf_counter() - t0, 1)
    res["total_cpu_seconds"] = round(time.process_time() - c0, 1)
    return res, hist, model


@torch.no_grad()
def alpha_star(model, stem, cache, train_eval, pairs, alpha):
    """Quantiles of alpha* over the training pairs (trained model, eval mode, first cached crop of each)."""
    feat = stem.trunk(cache.feats[:, 0].float())
    ref = pairs.ref_index
    d, margin, a_star = hinge_stats(feat, feat[ref], train_eval.x, train_eval.q, train_eval.x[ref],
                                    train_eval.q[ref], alpha)
    qs = torch.quantile(a_star, torch.tensor([0.1, 0.5, 0.9])).tolist()
    return dict(q10=qs[0], q50=qs[1], q90=qs[2], active_share_at_alpha=float((margin > d).float().mean()),
                feat_dist_median=float(d.median()), margin_median=float(margin.median()))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--name", required=True)
    ap.add_argument("--scene", default="indoor")
    ap.add_argument("--terms", default="G")
    ap.add_argument("--init", default="pretrained", help="scratch | pretrained | a backbone state-dict file")
    ap.add_argument("--freeze", type=int, default=0, help="compact CNN blocks frozen (0-4; 4 freezes the whole backbone)")
    ap.add_argument("--crops", type=int, default=0, help="cached crops per image (0: no cache)")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--schedule", default="cosine", choices=("cosine", "step", "const"))
    ap.add_argument("--warmup", type=int, default=0)
    ap.add_argument("--alpha", type=float, default=10.0)
    ap.add_argument("--eval-every", type=int, default=5)
    ap.add_argument("--val-seq", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--test", action="store_true", help="evaluate the test split once, at the end")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "regime_runs"))
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--save", default=None, help="write the final model's state dict here")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    a.load_start = list(os.getloadavg())
    if a.crops and not a.freeze:
        ap.error("--crops needs --freeze >= 1 (only a frozen stem's output can be cached)")
    res, hist, model = train(a)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.save:
        Path(a.save).parent.mkdir(parents=True, exist_ok=True)
        torch.save(model.state_dict(), a.save)
    (out / f"{a.name}.json").write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps({k: res[k] for k in ("train_seconds", "train_cpu_seconds", "total_seconds", "total_cpu_seconds", "train", "val", "hinge_any_share")}
                     | ({"test": res["test"]} if "test" in res else {}) | {"curve": [(c["epoch"], round(c["val_pos"], 3)) for c in res["curve"]]}))


if __name__ == "__main__":
    main()
