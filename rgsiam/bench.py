"""Speed benchmarks, measured in one run on one machine (``python -m rgsiam bench`` or
``python benchmarks/bench_step.py``), written to ``results/bench.md``:

1. A full Siamese training step (B pairs = 2B images through the backbone as one batch, GPRU on both streams,
   RPRU, every loss of eq. final_loss, backward, Adam over the network and s_x, s_q) against a plain backbone
   step (the same 2B images, backbone forward, a trivial loss on the features, backward, Adam). Their ratio is
   the price of the paper's method over plain training of the same backbone; on the paper's model (ResNet50 at
   224 px, timed unless ``--quick`` or ``--no-paper``) it must stay <= 1.10, and the exit status says whether it
   did. The compact CNN of the cpu/tiny presets is timed too: its rows show the Siamese step's extra time, which
   is nearly fixed per step and therefore a larger share of a small backbone's step (``--sweep`` measures that:
   narrower heads, larger images, ResNet18). The two steps alternate, so that a noisy, shared machine slows
   both alike; medians are reported.
2. The data loader's images/s (PairDataset over the preset's synthetic scene, two images per pair) against what
   training consumes (2B images per Siamese step).
3. Single-image inference latency (one stream, eval mode, batch 1).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import torch

from .arguments import add_bench_arguments, bench_out
from .build import build_loss, build_model, build_optimizer
from .config import Config, check_output_file
from .runtime import cpu_info, resolve_amp, resolve_channels_last, resolve_device, to_device, usable_cores
from .train import TrainStep



def _batch(cfg: Config, device, cl: bool, n: int | None = None):
    B = n or cfg.batch_size
    g = torch.Generator().manual_seed(0)
    img = torch.randn(2 * B, 3, cfg.image_size, cfg.image_size, generator=g)
    x = torch.randn(2 * B, 3, generator=g)
    q = torch.nn.functional.normalize(torch.randn(2 * B, 4, generator=g), dim=-1)
    q = q * torch.sign(q[:, :1])
    from .geometry import relative_pose

    x_rel, q_rel = relative_pose(x[:B], q[:B], x[B:], q[B:])
    b = {"image": img[:B], "image_ref": img[B:], "x": x[:B], "q": q[:B], "x_ref": x[B:], "q_ref": q[B:],
         "x_rel": x_rel, "q_rel": q_rel}
    return to_device(b, device, cl)


def _sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()
    elif device.type == "mps":
        torch.mps.synchronize()


def make_steps(cfg: Config, device) -> tuple:
    """``(siamese, baseline, use_amp, channels_last)``: two zero-argument functions that each run one training step
    on the same 2B random images: the full Siamese step (TrainStep: pair through the backbone, both heads, every
    loss, backward, Adam over the network and s_x, s_q) and a plain backbone step (forward, a trivial loss on the
    features, backward, Adam). Shared by :func:`bench_steps` and ``profile_overhead.py``."""
    use_amp = resolve_amp(cfg.amp, device)
    cl = resolve_channels_last(cfg.channels_last, device, use_amp)
    torch.manual_seed(0)
    model, loss_fn = build_model(cfg.replace(pretrained=False)), build_loss(cfg)
    model.to(device).train()
    loss_fn.to(device)
    plain = build_model(cfg.replace(pretrained=False)).backbone.to(device).train()
    if cl:
        model.to(memory_format=torch.channels_last)
        plain.to(memory_format=torch.channels_last)
    opt = build_optimizer(cfg, model, loss_fn)
    opt_plain = torch.optim.Adam(plain.parameters(), lr=cfg.lr, betas=tuple(cfg.betas), weight_decay=cfg.weight_decay,
                                 fused=device.type in ("cpu", "cuda"))
    step = TrainStep(model, loss_fn, device.type, use_amp)
    batch = _batch(cfg, device, cl)
    both = torch.cat((batch["image"], batch["image_ref"]))  # the same 2B images, one backbone call

    def siamese():
        total, _ = step(batch)
        opt.zero_grad(set_to_none=True)
        total.backward()
        opt.step()

    def baseline():
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=use_amp):
            f = plain(both)
        loss = f.float().pow(2).mean()
        opt_plain.zero_grad(set_to_none=True)
        loss.backward()
        opt_plain.step()

    return siamese, baseline, use_amp, cl


def bench_steps(cfg: Config, device, repeats: int = 10, warmup: int = 2) -> dict:
    """Seconds of a Siamese step and of a plain backbone step on the same 2B images, run in alternation.

    ``siamese_s`` and ``plain_s`` are medians over the repeats. ``ratio`` and ``extra_ms`` are the medians of the
    per-repeat ratio and difference of the two steps run back to back, which cancels most of the slow drift of a
    shared machine's speed (a ratio of the two medians can mix a fast minute for one step with a slow one for the
    other). ``cpu_ratio`` is the same paired median of process CPU time.
    """
    siamese, baseline, use_amp, cl = make_steps(cfg, device)
    ts, tp, cs, cp = [], [], [], []  # wall-clock and process CPU seconds
    for i in range(warmup + repeats):
        order = ((siamese, ts, cs), (baseline, tp, cp)) if i % 2 == 0 else ((baseline, tp, cp), (siamese, ts, cs))
        for fn, acc, cacc in order:
            _sync(device)
            t, c = time.perf_counter(), time.process_time()
            fn()
            _sync(device)
            if i >= warmup:
                acc.append(time.perf_counter() - t)
                cacc.append(time.process_time() - c)
    s, p = statistics.median(ts), statistics.median(tp)
    return {"siamese_s": s, "plain_s": p, "ratio": statistics.median(a / b for a, b in zip(ts, tp)),
            "extra_ms": 1000 * statistics.median(a - b for a, b in zip(ts, tp)),
            "cpu_ratio": statistics.median(a / b for a, b in zip(cs, cp) if b > 0),
            "amp": use_amp, "channels_last": cl, "images_per_step": 2 * cfg.batch_size,
            "train_images_per_s": 2 * cfg.batch_size / s, "backbone": cfg.backbone, "image_size": cfg.image_size,
            "batch_size": cfg.batch_size}


def bench_loader(cfg: Config, max_batches: int = 20) -> dict:
    """Images/s of the training DataLoader (PairDataset, preset's transforms, workers, cache): a cold pass
    (decoding from disk) and a warm pass, after one untimed pass over every pair has filled the caches (when
    cfg.cache; from the second epoch on, training reads only cached images)."""
    from rgsiam.data import PairDataset
    from rgsiam.train import build_datasets

    train = build_datasets(cfg)[0]
    pairs = PairDataset(train, strategy=cfg.pairs, seed=cfg.seed)
    out = {}
    for name in ("cold", "warm"):
        if name == "warm" and cfg.cache:
            for i in range(len(pairs)):  # what the first epoch does: every image decoded once
                pairs[i]
        loader = torch.utils.data.DataLoader(pairs, batch_size=cfg.batch_size, shuffle=True,
                                             num_workers=cfg.num_workers)
        n, t = 0, time.perf_counter()
        for i, b in enumerate(loader):
            n += 2 * b["image"].shape[0]
            if i + 1 >= max_batches:
                break
        out[f"{name}_images_per_s"] = n / (time.perf_counter() - t)
    out["pairs"] = len(pairs)
    return out


def bench_latency(cfg: Config, device, repeats: int = 30) -> dict:
    """Median single-image inference latency (ms), float32 and under the run's autocast setting."""
    use_amp = resolve_amp(cfg.amp, device)
    cl = resolve_channels_last(cfg.channels_last, device, use_amp)
    torch.manual_seed(0)
    model = build_model(cfg.replace(pretrained=False)).to(device).eval()
    if cl:
        model.to(memory_format=torch.channels_last)
    img = torch.randn(1, 3, cfg.image_size, cfg.image_size, device=device)
    if cl:
        img = img.contiguous(memory_format=torch.channels_last)
    res = {}
    for name, amp in (("fp32", False), ("amp", use_amp)):
        if name == "amp" and not use_amp:
            continue
        ts = []
        with torch.no_grad():
            for i in range(repeats + 3):
                _sync(device)
                t = time.perf_counter()
                with torch.autocast(device.type, dtype=torch.bfloat16, enabled=amp):
                    model(img)
                _sync(device)
                if i >= 3:
                    ts.append(time.perf_counter() - t)
        res[f"latency_{name}_ms"] = 1000 * statistics.median(ts)
    return res


BOUND = 1.10  # Siamese step / plain backbone step, on the paper's model

# --sweep: what sets the ratio. Variants of the cpu preset: (label, overrides). Narrower heads than the paper's
# 1024, larger images (a longer backbone step at the same head cost), a ResNet18 backbone.
SWEEP = (
    ("compact, 64 px, hidden 256", dict(hidden=256)),
    ("compact, 64 px, hidden 128", dict(hidden=128)),
    ("compact, 96 px", dict(image_size=96, resize=108)),
    ("compact, 128 px", dict(image_size=128, resize=144)),
    ("resnet18, 64 px", dict(backbone="resnet18")),
)


def verdict(results: dict) -> tuple[bool | None, str]:
    """(met, sentence): the bound on the paper's model, or None when it was not timed."""
    paper = results["steps"].get("paper")
    if paper is None:
        return None, (f"The {BOUND:.2f} bound applies to the paper's model (ResNet50 at 224 px), which this run did "
                      "not time (--quick or --no-paper).")
    ok = paper["ratio"] <= BOUND
    return ok, (f"**Bound on the paper's model** (ResNet50 at 224 px, {paper['batch_size']} pairs): ratio "
                f"{paper['ratio']:.3f}, {'within' if ok else 'ABOVE'} {BOUND:.2f}.")


def render(results: dict) -> str:
    """``results/bench.md``: the machine, the step table and verdict, the sweep, the loader and the latency."""
    lines = _render_machine(results) + _render_steps(results) + _render_sweep(results)
    return "\n".join(lines + _render_loader(results) + _render_latency(results)) + "\n"


def _render_machine(results: dict) -> list:
    m, lines = results["machine"], []
    lines += ["# Benchmarks", "",
              f"Written by `{m['command']}` on {m['date']}.", ""]
    if m.get("quick"):
        lines += ["**A smoke test, not a measurement** (`--quick`: 2 repeats of each step): its times and ratios "
                  "can be off by any factor, above all on a loaded machine. Measure without `--quick`.", ""]
    lines += [f"- machine: {m['cpu']}, {m['cores']} cores visible, torch threads {m['threads']}",
              f"- torch {m['torch']}, Python {m['python']}, {m['platform']}",
              f"- 1-minute load average {m['load_start']} at the start, {m['load_end']} at the end (the Siamese and "
              "plain steps alternate, so both see the same load, whatever else ran)",
              f"- device {m['device']}, bf16 autocast {'on' if m['amp'] else 'off'}, channels_last "
              f"{'on' if m['channels_last'] else 'off'}",
              f"- model: {m['backbone']} at {m['image_size']} px, batch {m['batch_size']} pairs "
              f"({2 * m['batch_size']} images per step)", ""]
    return lines


def _render_steps(results: dict) -> list:
    m, lines = results["machine"], []
    head = ("| preset | backbone, px, pairs | threads | Siamese step (s) | plain backbone step (s) | extra (ms) | "
            "ratio | CPU-time ratio | train images/s |")
    rule = "|:---|:---|---:|---:|---:|---:|---:|---:|---:|"

    def row(name, r):
        return (f"| {name} | {r['backbone']}, {r['image_size']}, {r['batch_size']} | {r.get('threads', m['threads'])} | "
                f"{r['siamese_s']:.4f} | {r['plain_s']:.4f} | {r['extra_ms']:.1f} | {r['ratio']:.3f} | "
                f"{r['cpu_ratio']:.3f} | {r['train_images_per_s']:.0f} |")

    lines += [head, rule] + [row(name.split(",")[0], r) for name, r in results["steps"].items()] + [""]
    lines += [verdict(results)[1], ""]
    compact = [r for r in results["steps"].values() if r["backbone"] == "compact"]
    if compact:
        one = len(compact) == 1
        lines += [f"The compact CNN of the `cpu` and `tiny` presets is a stand-in chosen for speed, not the paper's "
                  f"model: its whole backbone step takes {_span([r['plain_s'] * 1000 for r in compact], '.0f')} ms, "
                  f"and the Siamese step adds {_span([r['extra_ms'] for r in compact], '.1f')} ms "
                  "to it (the GPRU and RPRU forward and backward, dropout's random masks, the losses' autograd graph, "
                  "Adam over the heads; `python benchmarks/profile_overhead.py` lists them by operator): "
                  f"ratio{'' if one else 's'} {_span([r['ratio'] for r in compact], '.2f')}"
                  f"{', above the bound' if all(r['ratio'] > BOUND for r in compact) else ''}.", ""]
    return lines


def _span(values: list[float], fmt: str) -> str:
    """``"lo-hi"`` of ``values`` formatted with ``fmt``, or the one value when both ends print alike."""
    lo, hi = format(min(values), fmt), format(max(values), fmt)
    return lo if lo == hi else f"{lo}-{hi}"


def _render_sweep(results: dict) -> list:
    m, lines = results["machine"], []
    if results.get("sweep"):
        lines += ["What sets the ratio (`--sweep`: variants of the cpu preset, same thread count):", "",
                  "| variant | plain backbone step (ms) | extra (ms) | ratio |", "|:---|---:|---:|---:|"]
        for name, r in results["sweep"].items():
            lines.append(f"| {name} | {r['plain_s'] * 1000:.1f} | {r['extra_ms']:.1f} | {r['ratio']:.3f} |")
        base = results["steps"].get("cpu") if results["steps"].get("cpu", {}).get("threads") == m["threads"] else None
        narrow = [(k, r) for k, r in results["sweep"].items() if "hidden" in k]
        longest = max(results["sweep"].items(), key=lambda kv: kv[1]["plain_s"])
        lines.append("")
        if base and narrow:
            k, r = min(narrow, key=lambda kv: int(kv[0].rsplit(" ", 1)[1]))
            lines.append(f"Narrowing the heads from 1024 to {k.rsplit(' ', 1)[1]} takes the extra time from "
                         f"{base['extra_ms']:.1f} to {r['extra_ms']:.1f} ms (ratio {r['ratio']:.3f}): the losses, "
                         "dropout and the rest of the step stay.")
        lines += [f"The longest backbone step of the sweep ({longest[0]}, {longest[1]['plain_s'] * 1000:.0f} ms) has "
                  f"ratio {longest[1]['ratio']:.3f}.", ""]
    return lines


def _render_loader(results: dict) -> list:
    m, lines = results["machine"], []
    if "loader" in results:
        L, s = results["loader"], results["steps"][m["preset"]]
        lines += ["| loader | images/s |", "|:---|---:|",
                  f"| cold (decode from disk) | {L['cold_images_per_s']:.0f} |",
                  f"| warm (cache={m['cache']}) | {L['warm_images_per_s']:.0f} |",
                  f"| training consumes | {s['train_images_per_s']:.0f} |", "",
                  f"Loader/consumption (warm): {L['warm_images_per_s'] / s['train_images_per_s']:.1f}x "
                  f"(num_workers={m['num_workers']}; > 1 means the loader keeps up). The warm pass reads from the "
                  "second epoch on, when the images and the output of the transform's deterministic steps are cached.",
                  ""]
    return lines


def _render_latency(results: dict) -> list:
    lines = []
    lat = results["latency"]
    lines += ["| single-image inference | latency (ms) |", "|:---|---:|"]
    for k, v in lat.items():
        lines.append(f"| {k.replace('latency_', '').replace('_ms', '')} | {v:.2f} |")
    lines += ["", "The Siamese step sends the pair through the backbone as one concatenated batch (bf16 where "
              "autocast is on), so its extra cost over the plain step is one GPRU call on the features of both "
              "streams, the RPRU (both in float32) and the losses, with their share of the Adam update."]
    return lines


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="rgsiam bench", description=__doc__.splitlines()[0])
    add_bench_arguments(ap)  # the same options, help and defaults as ``python -m rgsiam bench``
    return ap


def _time_presets(a, cfg: Config, device, reps: int) -> dict:
    """The step comparison for the chosen preset, the others asked for, and the paper's model, per thread count."""
    default_also = [] if a.quick else [p for p in ("cpu", "tiny") if p != a.preset]
    names = [a.preset] + (a.also if a.also is not None else default_also)
    if not (a.quick or a.no_paper) and "paper" not in names:
        names.append("paper")
    threads0 = torch.get_num_threads()
    thread_counts = a.threads or ([threads0] if a.quick or device.type != "cpu" else sorted({threads0, 1}, reverse=True))
    steps = {}
    for n in names:
        c = cfg if n == a.preset else Config.preset(n, device=cfg.device)
        if n == "paper" and device.type == "cpu":
            c = c.replace(batch_size=8)  # resnet50 at 224 px: 16 images per step on a CPU
        counts = [threads0] if n == "paper" else thread_counts
        own = threads0 if threads0 in counts else counts[0]  # the preset's own row: the report and verdict read it
        for t in counts:
            torch.set_num_threads(t)
            key = n if t == own else f"{n}, {t} thread{'s' if t > 1 else ''}"
            steps[key] = dict(bench_steps(c, device, repeats=reps), threads=t)
            print(f"{key}: siamese {steps[key]['siamese_s']:.4f} s, plain {steps[key]['plain_s']:.4f} s, "
                  f"ratio {steps[key]['ratio']:.3f}", flush=True)
    torch.set_num_threads(threads0)
    return steps


def _time_sweep(cfg: Config, device, reps: int) -> dict:
    base, sweep = Config.preset("cpu", device=cfg.device), {}
    for label, over in SWEEP:
        r = bench_steps(base.replace(**over), device, repeats=reps if over.get("backbone") else 3 * reps)
        sweep[label] = r
        print(f"{label}: extra {r['extra_ms']:.1f} ms, ratio {r['ratio']:.3f}", flush=True)
    return sweep


def bench_command(a) -> str:
    """The command that reruns this benchmark as parsed in ``a`` (options left at their defaults are omitted)."""
    parts = ["python -m rgsiam bench --preset", a.preset]
    parts += [f for f, on in (("--sweep", a.sweep), ("--no-paper", a.no_paper), ("--quick", a.quick)) if on]
    if a.also is not None:
        parts += ["--also", *a.also]
    if a.threads:
        parts += ["--threads", *map(str, a.threads)]
    if a.repeats != 10 and not a.quick:
        parts += ["--repeats", str(a.repeats)]
    if a.device:
        parts += ["--device", a.device]
    return " ".join(parts)


def _load_average() -> float | None:
    """The 1-minute load average, rounded (None where the OS has none)."""
    return round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None


def _machine(a, cfg: Config, device, step: dict, load_start) -> dict:
    """The header's facts; the model, batch and thread count are those of the preset's own row (``step``), which
    is what was timed (the paper preset runs 8 pairs a step on a CPU)."""
    return {
        "preset": a.preset, "command": bench_command(a), "date": time.strftime("%Y-%m-%d"), "cpu": cpu_info()["model"],
        "cores": usable_cores(), "threads": step.get("threads", torch.get_num_threads()),
        "torch": str(torch.__version__), "python": platform.python_version(), "platform": platform.platform(),
        "device": str(device), "amp": step["amp"], "channels_last": step["channels_last"],
        "backbone": step["backbone"], "image_size": step["image_size"], "batch_size": step["batch_size"],
        "num_workers": cfg.num_workers, "cache": cfg.cache, "load_start": load_start, "load_end": _load_average(),
        "quick": bool(a.quick),
    }




def main(argv=None) -> int:
    """Time, write ``--out`` and print it; exit status 1 when the paper's model was timed above the bound."""
    a = _parser().parse_args(argv)
    out = check_output_file(bench_out(a), "--out", ".md")  # before minutes of timing
    reps = 2 if a.quick else a.repeats
    load_start = _load_average()
    cfg = Config.preset(a.preset, **({"device": a.device} if a.device else {}))
    device = resolve_device(cfg.device)
    results = {"steps": _time_presets(a, cfg, device, reps)}
    threads0 = torch.get_num_threads()
    # the sweep, loader and latency run at the thread count of the preset's own row, which the header names and
    # the sweep's baseline is (with --threads it need not be the process's own count)
    torch.set_num_threads(results["steps"][a.preset]["threads"])
    try:
        if a.sweep:
            results["sweep"] = _time_sweep(cfg, device, reps)
        if cfg.data == "synthetic":
            results["loader"] = bench_loader(cfg, max_batches=3 if a.quick else 20)
        results["latency"] = bench_latency(cfg, device, repeats=5 if a.quick else 30)
    finally:
        torch.set_num_threads(threads0)
    results["machine"] = _machine(a, cfg, device, results["steps"][a.preset], load_start)
    text = render(results)
    print(text)  # first: the measurements survive a write that fails
    out.write_text(text)
    print(f"written {out}")
    ok, sentence = verdict(results)
    print(sentence.replace("**", ""))
    return 1 if ok is False else 0
