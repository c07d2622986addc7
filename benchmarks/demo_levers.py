"""Levers on the demo's generalisation gap, chosen on validation (issue 12; protocol in ``demo_levers.md``).

    python benchmarks/demo_levers.py --name pool2 --set pool=2          # one run, one torch thread
    python benchmarks/demo_levers.py --report                           # the table of every recorded run

One run is the demo's configuration as it stood before this study (``rgsiam.demo.demo_config("cpu")`` with the
fields of ``rgsiam.demo.DEMO_LEVERS`` back at their ``rgsiam.demo.DEMO_BASE`` or ``cpu`` preset values: the full
model G+C+R+M, MDLoss, next pairs, the shipped pretrained backbone, lr 2e-3, alpha 100, cosine over 30 epochs,
the indoor scene's 6 sequences at 96x72) with the ``--set`` overrides, trained by ``rgsiam.train.fit``. ``fit``
evaluates the validation sequence every ``eval_every`` epochs (5 unless overridden) and the test split once, on
the final model; the choice between runs reads validation only. Each run writes
``benchmarks/demo_levers_runs/<name>.json``: the overrides, train / val / test medians, the validation curve,
seconds, the whole Config, the git commit checked out at its start and the start time; an existing record is
never overwritten.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

OUT = ROOT / "benchmarks" / "demo_levers_runs"


def _value(text: str):
    """``"2"`` -> 2, ``"0.2"`` -> 0.2, ``"true"`` -> True, anything else stays a string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def lever_config(overrides: dict, seed: int):
    """The Config of one run: the demo as it stood (each field of ``DEMO_LEVERS`` back at its ``DEMO_BASE`` or
    ``cpu`` preset value) with ``overrides``; ``ValueError`` for a field Config does not have."""
    from rgsiam.config import Config
    from rgsiam.demo import DEMO_BASE, DEMO_LEVERS, demo_config

    cpu = Config.preset("cpu")
    as_it_stood = {k: DEMO_BASE.get(k, getattr(cpu, k)) for k in DEMO_LEVERS}
    return demo_config("cpu", seed=seed, **{**as_it_stood, **overrides})


def _commit() -> str:
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def run(name: str, overrides: dict, seed: int, threads: int, out: Path, fit=None) -> dict:
    """Train one run on ``threads`` torch threads and write its record ``out/<name>.json`` (refused if it
    exists). ``fit`` defaults to ``rgsiam.train.fit`` (tests pass a stand-in)."""
    import torch

    if fit is None:
        from rgsiam.train import fit
    path = out / f"{name}.json"
    if path.exists():
        raise FileExistsError(f"{path} exists: records are never overwritten; choose another --name")
    torch.set_num_threads(threads)
    cfg = lever_config(overrides, seed)
    start, commit = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()), _commit()
    t0, c0 = time.perf_counter(), time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        r = fit(cfg, out_dir=Path(tmp) / "run", progress=False)
    m = r["metrics"]
    med = lambda s: {"pos": round(s["median_pos"], 4), "rot": round(s["median_rot"], 3)}  # noqa: E731
    rec = {"name": name, "overrides": overrides, "seed": seed, "threads": threads,
           "train": med(m["train"]), "val": med(m["val"]), "test": med(m),
           "val_curve": [[e["epoch"], round(e["median_pos"], 4)] for e in r["history"]["evals"]],
           "train_seconds": round(m["train_seconds"], 1), "wall_seconds": round(time.perf_counter() - t0, 1),
           "cpu_seconds": round(time.process_time() - c0, 1), "load_avg": round(os.getloadavg()[0], 2),
           "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "started": start, "commit": commit,
           "config": cfg.to_dict()}
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(rec, indent=1) + "\n")
    return rec


# Adopted when faster and within SPEED_SLACK, on validation, of what they speed up.
SPEED_LEVERS = ("freeze_blocks", "stem_crops")
SPEED_SLACK = 0.07  # m: half the seed-to-seed range of the full model's validation error (results/regime.md)


def load(out: Path = OUT) -> list[dict]:
    """Every recorded run, oldest first (ties by name)."""
    return sorted((json.loads(p.read_text()) for p in Path(out).glob("*.json")), key=lambda r: (r["date"], r["name"]))


def _grouped(records: list[dict], base: dict | None = None) -> tuple[dict[int, dict], dict[str, list[dict]]]:
    """``(reference run by seed, runs by lever)``: the runs whose overrides are ``base`` (default: none) keyed
    by seed (two of one seed are a ValueError), the others grouped by their overrides."""
    ref: dict[int, dict] = {}
    by_lever: dict[str, list[dict]] = {}
    for r in records:
        if r["overrides"] != (base or {}):
            by_lever.setdefault(json.dumps(r["overrides"], sort_keys=True), []).append(r)
        elif r["seed"] in ref:
            raise ValueError(f"two reference runs of seed {r['seed']}: {ref[r['seed']]['name']}, {r['name']}")
        else:
            ref[r["seed"]] = r
    return ref, by_lever


def _faster_and_close(runs: list[dict], base: dict[int, dict]) -> bool:
    """Every run of ``runs`` has a run of its seed in ``base``, trained faster than it, and ended at most
    :data:`SPEED_SLACK` above it on validation."""
    return all(r["seed"] in base and r["train_seconds"] < base[r["seed"]]["train_seconds"]
               and r["val"]["pos"] <= base[r["seed"]]["val"]["pos"] + SPEED_SLACK for r in runs)


def _accuracy_part(over: dict) -> dict:
    return {k: v for k, v in over.items() if k not in SPEED_LEVERS}


def choose(records: list[dict]) -> dict:
    """The protocol's selection rule (``demo_levers.md``) on validation medians alone: the overrides the demo
    adopts (``{}``: the demo as it stood).

    An accuracy lever (one that sets a field outside :data:`SPEED_LEVERS`) passes when its validation error is
    below the reference's on every seed it ran; of those that pass, the lowest mean per-seed ratio lever /
    reference wins. A speed lever is then checked against the lever it speeds up, the winner (or the reference
    when none won): a run whose overrides are the winner's with other :data:`SPEED_LEVERS` values passes when it
    trained faster and ended at most :data:`SPEED_SLACK` above the winner on validation, on every seed it ran
    (of several, the lowest mean ratio of training seconds). A combination is only adopted when it was run as
    such. Runs of a seed without a reference run, and runs that change ``terms`` (diagnostics), choose nothing.
    Two reference runs of one seed are an error."""
    ref, by_lever = _grouped(records)
    accuracy = []
    for runs in by_lever.values():
        over = runs[0]["overrides"]
        if "terms" in over or any(r["seed"] not in ref for r in runs) or not _accuracy_part(over):
            continue
        if all(r["val"]["pos"] < ref[r["seed"]]["val"]["pos"] for r in runs):
            accuracy.append((sum(r["val"]["pos"] / ref[r["seed"]]["val"]["pos"] for r in runs) / len(runs), over))
    winner = min(accuracy, key=lambda t: t[0])[1] if accuracy else {}
    base = ref if not winner else {r["seed"]: r for r in by_lever[json.dumps(winner, sort_keys=True)]}
    faster = []
    for runs in by_lever.values():
        over = runs[0]["overrides"]
        if over == winner or "terms" in over or _accuracy_part(over) != _accuracy_part(winner):
            continue
        if _faster_and_close(runs, base):
            faster.append((sum(r["train_seconds"] / base[r["seed"]]["train_seconds"] for r in runs) / len(runs), over))
    return min(faster, key=lambda t: t[0])[1] if faster else winner


# Round 10 (demo_levers.md): speed levers on the demo round 9 adopted, every run on one machine.
ROUND10 = OUT / "round10"
ROUND10_AMD = ROUND10 / "amd"  # the runs after the machine changed (round 10 amendment)
ROUND10_BASE = {"freeze_blocks": 2, "stem_crops": 8, "scene_params": {"width": 96, "height": 72, "sequences": 16},
                "val_sequences": [5], "epochs": 50}
ROUND10_SPEED = ("freeze_blocks", "stem_crops", "epochs")
ROUND10_SLACK = 0.09  # relative: 0.07 m was 9 % of the validation error it was set at (amendment 1)


def choose_speed(records: list[dict], base: dict = ROUND10_BASE, fields: tuple = ROUND10_SPEED) -> dict:
    """Round 10's rule on validation medians alone: the overrides the demo adopts, ``base`` when no lever passes.

    A lever is a run whose overrides are ``base``'s except in ``fields`` (round 10: :data:`ROUND10_SPEED`;
    round 11: :data:`ROUND11_SPEED`). It passes when, on
    every seed it ran, ``base`` ran too, it trained in fewer seconds than that run and its validation error is at
    most ``1 + ROUND10_SLACK`` times that run's; of those that pass, the lowest mean per-seed ratio of training
    seconds wins. Runs that change anything else (diagnostics) choose nothing; two base runs of one seed are a
    ValueError."""
    ref, by_lever = _grouped(records, base)
    rest = lambda over: {k: v for k, v in over.items() if k not in fields}  # noqa: E731
    passing = []
    for runs in by_lever.values():
        over = runs[0]["overrides"]
        if rest(over) != rest(base):
            continue
        if all(r["seed"] in ref and r["train_seconds"] < ref[r["seed"]]["train_seconds"]
               and r["val"]["pos"] <= (1 + ROUND10_SLACK) * ref[r["seed"]]["val"]["pos"] for r in runs):
            passing.append((sum(r["train_seconds"] / ref[r["seed"]]["train_seconds"] for r in runs) / len(runs), over))
    return min(passing, key=lambda t: t[0])[1] if passing else base


# Round 11 (demo_levers.md): sparser training sequences of more of the room, for the 3-minute target.
ROUND11 = OUT / "round11"
ROUND11_BASE = ROUND10_BASE
ROUND11_QUICK = {**ROUND10_BASE, "scene_params": {"width": 96, "height": 72, "sequences": 8}, "epochs": 30}
ROUND11_SPEED = ("scene_params", "epochs")  # a round-11 lever changes the scene (sequences, stride) or the length
ROUND12_QUICK_FIELDS = (*ROUND11_SPEED, "lr", "batch_size")  # round 12: what a quick-demo lever may change


def _ranked_below(ref: dict[int, dict], by_lever: dict[str, list[dict]], accept) -> list[dict]:
    """The overrides of the levers in ``by_lever`` that ``accept(overrides)`` takes and whose validation error is
    below the ``ref`` run of the same seed on every seed they ran, best first by the mean per-seed ratio."""
    ranked = []
    for runs in by_lever.values():
        over = runs[0]["overrides"]
        if accept(over) and all(r["seed"] in ref and r["val"]["pos"] < ref[r["seed"]]["val"]["pos"] for r in runs):
            ranked.append((sum(r["val"]["pos"] / ref[r["seed"]]["val"]["pos"] for r in runs) / len(runs), over))
    return [over for _, over in sorted(ranked, key=lambda t: t[0])]


def choose_quick(records: list[dict], quick: dict = ROUND11_QUICK, base: dict = ROUND11_BASE,
                 fields: tuple = ROUND12_QUICK_FIELDS) -> list[dict]:
    """Rounds 11-12's rule for ``demo --quick``, on validation medians alone: the levers (runs whose overrides are
    ``base``'s except in ``fields``, round 12's :data:`ROUND12_QUICK_FIELDS`; neither ``base`` nor ``quick``)
    whose validation error is below the ``quick`` run of the same seed on every seed they ran, best first by the
    mean per-seed ratio to it. The first whose fresh-clone ``demo --quick`` takes at most 3 minutes replaces it
    (measured after the choice; ``demo_levers.md``); an empty list keeps ``quick``. Two ``quick`` runs of one
    seed are a ValueError."""
    rest = lambda over: {k: v for k, v in over.items() if k not in fields}  # noqa: E731
    return _ranked_below(*_grouped(records, quick), lambda over: over != base and rest(over) == rest(base))


def quick_records(records: list[dict]) -> list[dict]:
    """The records ``choose_quick`` reads: rounds 11-12's. Round 13's (``r13-*``) are levers of the default demo,
    run after the quick demo's choice, and choose nothing for it."""
    return [r for r in records if not r["name"].startswith("r13-")]


def choose_lr(records: list[dict], base: dict = ROUND11_BASE) -> float | None:
    """Round 13's rule, on validation medians alone: the ``lr`` of the runs whose overrides are ``base``'s plus
    an ``lr`` when their validation error is below the ``base`` run of the same seed on every seed they ran
    (the lowest mean per-seed ratio of several), else None (``base`` keeps its lr)."""
    only_lr = lambda over: "lr" in over and {k: v for k, v in over.items() if k != "lr"} == base  # noqa: E731
    ranked = _ranked_below(*_grouped(records, base), only_lr)
    return ranked[0]["lr"] if ranked else None


def label(overrides: dict) -> str:
    """``"pool=2, jitter=0.2"``; a ``scene_params`` override shows only what it changes in the demo's scene
    (``scene: sequences=8``)."""
    from rgsiam.demo import DEMO_SCENE

    parts = []
    for k, v in overrides.items():
        if k == "scene_params" and isinstance(v, dict):
            changed = {a: b for a, b in v.items() if DEMO_SCENE.get(a) != b}
            dropped = [a for a in DEMO_SCENE if a not in v]
            v = ", ".join([f"{a}={b}" for a, b in changed.items()] + [f"{a} default" for a in dropped])
            parts.append(f"scene: {v or 'as the demo'}")
        else:
            parts.append(f"{k}={v}")
    return ", ".join(parts)


def report(out: Path, base: dict | None = None, fields: tuple = ROUND10_SPEED) -> str:
    """The table of the runs recorded in ``out``, their paired ratios and the rule's choice: ``choose``, or with
    ``base`` (round 10) :func:`choose_speed` against the runs of ``base``, each run labelled by what it changes;
    with round 11's ``fields`` (:data:`ROUND11_SPEED`) also :func:`choose_quick`."""
    rows = load(out)
    fmt = lambda s: f"{s['pos']:.3f} m, {s['rot']:.1f}°"  # noqa: E731
    lines = ["| run | overrides | seed | train | val | test (once, chooses nothing) | val curve (epoch: m) | "
             "train s | wall s |", "|:---|:---|---:|:---|:---|:---|:---|---:|---:|"]
    for r in rows:
        over = label(_changes(r["overrides"], base)) or ("(demo as it stood)" if base is None else "(round 9's demo)")
        curve = ", ".join(f"{e}: {p:.3f}" for e, p in r["val_curve"])
        lines.append(f"| {r['name']} | {over} | {r['seed']} | {fmt(r['train'])} | {fmt(r['val'])} | "
                     f"{fmt(r['test'])} | {curve} | {r['train_seconds']:.0f} | {r['wall_seconds']:.0f} |")
    lines += ["", *paired_markdown(rows, base)]
    if base is None:
        lines.append(f"\nThe selection rule on these records (`choose`): {choose(rows) or 'the demo as it stood'}.")
    elif fields == ROUND10_SPEED:
        lines.append(f"\nThe selection rule on these records (`choose_speed`): {choose_speed(rows, base)}.")
    else:
        lines.append(f"\nThe demo's rule on these records (`choose_speed` over {', '.join(fields)}): "
                     f"{choose_speed(rows, base, fields)}.")
        quick_rows = quick_records(rows)
        lines += ["", *paired_markdown(quick_rows, ROUND11_QUICK, "quick demo")]
        lines.append(f"\nThe quick demo's rule (`choose_quick`, rounds 11-12), best first: "
                     f"{choose_quick(quick_rows) or 'none'}.")
        lines.append(f"\nRound 13's rule (`choose_lr`): lr {choose_lr(rows) or 'unchanged'}.")
    return "\n".join(lines)


def _changes(over: dict, base: dict | None) -> dict:
    """What ``over`` sets differently from ``base`` (all of it without a base); a field of ``base`` that
    ``over`` leaves out shows as ``"default"``."""
    if base is None:
        return dict(over)
    return {**{k: v for k, v in over.items() if base.get(k) != v}, **{k: "default" for k in base if k not in over}}


def paired_markdown(rows: list[dict], base: dict | None = None, head: str | None = None) -> list[str]:
    """Per-seed ratios lever / reference of the median position error, for the levers run at more than one
    seed: mean ± std and a 95 % t interval (``rgsiam.protocol_report.t_interval``), validation and test. The
    reference is the runs without overrides, or those of ``base`` (then training seconds too), named ``head`` in
    the header (default: the demo as it stood, or round 9's demo)."""
    from rgsiam.protocol_report import t_interval

    ref, levers = _grouped(rows, base)
    head = head or ("demo as it stood" if base is None else "round 9's demo")
    out = [f"| lever / {head} | split | seeds | per seed | mean ± std | 95 % interval |",
           "|:---|:---|:---|:---|:---|:---|"]
    for runs in levers.values():
        runs = [r for r in runs if r["seed"] in ref]
        if len(runs) < 2:
            continue
        name = label(_changes(runs[0]["overrides"], base))
        for split in ("val", "test") if base is None else ("val", "test", "train_seconds"):
            get = (lambda r, s=split: r[s]) if split == "train_seconds" else (lambda r, s=split: r[s]["pos"])  # noqa: E731
            v = [get(r) / get(ref[r["seed"]]) for r in runs]
            mean, std, lo, hi = t_interval(v)
            out.append(f"| {name} | {split} | {', '.join(str(r['seed']) for r in runs)} | "
                       f"{', '.join(f'{x:.3f}' for x in v)} | {mean:.3f} ± {std:.3f} | [{lo:.3f}, {hi:.3f}] |")
    return out if len(out) > 2 else []


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--name", help="the run's name (its JSON file)")
    ap.add_argument("--set", nargs="*", action="extend", default=[], metavar="KEY=VALUE",
                    help="Config overrides, e.g. pool=2 (--set may be given more than once; each key once)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--report", action="store_true", help="print the table of the recorded runs")
    rounds = ap.add_mutually_exclusive_group()
    rounds.add_argument("--round10", action="store_true",
                        help="round 10: records in demo_levers_runs/round10 (unless --out), the report's rule choose_speed")
    rounds.add_argument("--round11", action="store_true",
                        help="round 11: records in demo_levers_runs/round11 (unless --out), the report's rules "
                             "choose_speed over the scene and the epochs, and choose_quick")
    a = ap.parse_args(argv)
    folder = ROUND10 if a.round10 else ROUND11 if a.round11 else OUT
    out = Path(folder if a.out == str(OUT) else a.out)
    if a.report:
        if a.round11:
            print(report(out, ROUND11_BASE, ROUND11_SPEED))
        else:
            print(report(out, ROUND10_BASE if a.round10 else None))
        return 0
    if not a.name:
        ap.error("--name is required for a run")
    bad = [s for s in a.set if "=" not in s]
    if bad:
        ap.error(f"--set takes KEY=VALUE, got {bad}")
    pairs = [s.split("=", 1) for s in a.set]
    keys = [k for k, _ in pairs]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        ap.error(f"--set {', '.join(twice)} given twice; give each key once")
    overrides = {k: _value(v) for k, v in pairs}
    try:
        lever_config(overrides, a.seed)
    except ValueError as e:
        ap.error(str(e))
    if (out / f"{a.name}.json").exists():
        ap.error(f"{out / (a.name + '.json')} exists: records are never overwritten")
    rec = run(a.name, overrides, a.seed, a.threads, out)
    print(json.dumps({k: rec[k] for k in ("name", "train", "val", "test", "train_seconds")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
