"""Training loop (rgsiam.train): fit, history, checkpoints, resume, NaN guard, DDP.

Every run uses the tiny preset cut to a few optimiser steps, so the whole file takes seconds on 2 cores.
"""

import json
from pathlib import Path
import math
import os
import random

import numpy as np
import pytest
import torch

from rgsiam import rng, runtime, train
from rgsiam.config import Config
from rgsiam.losses import RGSiamLoss, global_loss
from rgsiam.model import SiameseNet


def tiny(**kw):
    kw.setdefault("device", "cpu")
    return Config.preset("tiny", **kw)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """One short tiny run shared by several tests: 2 epochs with an evaluation after each."""
    out = tmp_path_factory.mktemp("run")
    return train.fit(tiny(epochs=2, eval_every=1), out_dir=out, progress=False)


def test_fit_returns_model_history_metrics(short_run):
    r = short_run
    assert set(r) >= {"model", "history", "metrics", "out_dir", "loss_fn", "config"}
    steps, evals = r["history"]["steps"], r["history"]["evals"]
    assert len(steps) == r["metrics"]["steps"] > 0
    for k in ("step", "epoch", "total", "L_Gx", "L_Gq", "L_Cx", "L_Rq", "L_metric", "s_x", "s_q", "lr"):
        assert k in steps[0], k
    assert [e["epoch"] for e in evals] == [1, 2] and {e["split"] for e in evals} == {"val"}
    m = r["metrics"]
    assert math.isfinite(m["median_pos"]) and math.isfinite(m["median_rot"]) and m["train_seconds"] > 0
    # train / val / test of the final model: the last validation is the final model's, all three on 40 frames
    assert m["val_sequences"] == [2] and m["val"]["median_pos"] == evals[-1]["median_pos"]
    assert m["n"] == m["val"]["n"] == m["train"]["n"] == 40 and m["train"]["median_pos"] != m["median_pos"]
    # the learned weights are trained with the network
    assert steps[-1]["s_x"] != 0.0 and steps[-1]["s_q"] != -3.0
    assert not r["model"].training
    files = {p.name for p in r["out_dir"].iterdir()}
    assert files == {"config.json", "history.json", "metrics.json", "last.pt", "best.pt"}
    # best.pt is the validation evaluation with the lowest median position error (its state and its value)
    best_eval = min(evals, key=lambda e: e["median_pos"])
    state = torch.load(r["out_dir"] / "best.pt", weights_only=True)
    assert state["step"] == best_eval["step"] and state["best"] == best_eval["median_pos"]


def test_optimizer_covers_loss_weights_without_decay():
    cfg = tiny()
    model, loss_fn = train.build_model(cfg), train.build_loss(cfg)
    opt = train.build_optimizer(cfg, model, loss_fn)
    net, lw = opt.param_groups
    assert net["weight_decay"] == cfg.weight_decay and lw["weight_decay"] == 0.0
    assert {id(p) for p in lw["params"]} == {id(p) for p in loss_fn.parameters()} and len(lw["params"]) == 2
    assert opt.defaults["betas"] == (0.9, 0.999)


def test_checkpoint_is_plain_weights_and_reloads(short_run):
    path = short_run["out_dir"] / "last.pt"
    ckpt = torch.load(path, weights_only=True)  # no code can run while loading
    assert ckpt["format"] == train.CHECKPOINT_FORMAT and ckpt["config"]["preset"] == "tiny"
    assert {"model", "optimizer", "loss_fn", "epoch", "step", "rng", "history"} <= set(ckpt)
    model, cfg, state = train.load_checkpoint(path)
    assert cfg == short_run["config"] and state["step"] == short_run["metrics"]["steps"]
    img = torch.rand(2, 3, cfg.image_size, cfg.image_size)
    torch.testing.assert_close(model(img).x, short_run["model"](img).x)


def test_checkpoint_from_other_preset_is_refused(short_run):
    path = short_run["out_dir"] / "last.pt"
    with pytest.raises(train.CheckpointError, match="backbone: checkpoint 'compact', this run 'resnet18'"):
        train.load_checkpoint(path, expect=tiny(backbone="resnet18"))
    with pytest.raises(train.CheckpointError, match="preset"):
        train.fit(Config.preset("cpu", device="cpu"), out_dir=short_run["out_dir"], resume=True, progress=False)


def test_checkpoint_whose_weights_do_not_fit_its_config_is_refused(short_run, tmp_path):
    ckpt = torch.load(short_run["out_dir"] / "last.pt", weights_only=True)
    name = next(k for k, v in ckpt["model"].items() if v.dim() == 2)  # a linear layer of the heads
    ckpt["model"][name] = torch.zeros(3, 5)
    torch.save(ckpt, tmp_path / "bad.pt")
    with pytest.raises(train.CheckpointError, match=rf"weights do not fit a SiameseNet\(compact, hidden="
                                                    rf"{short_run['config'].hidden}\):.*{name}"):
        train.load_checkpoint(tmp_path / "bad.pt")


def test_a_checkpoint_write_that_fails_keeps_the_previous_file_and_leaves_no_temporary(short_run, tmp_path,
                                                                                        monkeypatch):
    from rgsiam import checkpoint

    model, cfg, state = train.load_checkpoint(short_run["out_dir"] / "last.pt")
    loss_fn = train.build_loss(cfg)
    path = train.save_checkpoint(tmp_path / "last.pt", model, None, loss_fn, cfg, step=1)
    before = path.read_bytes()

    def failing_save(obj, f):  # atomic_torch_save hands torch.save a path (the archive is named after it)
        Path(f).write_bytes(b"half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(checkpoint.torch, "save", failing_save)
    with pytest.raises(OSError, match="disk full"):
        train.save_checkpoint(path, model, None, loss_fn, cfg, step=2)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["last.pt"]
    monkeypatch.undo()
    assert train.load_checkpoint(path)[2]["step"] == 1


def test_log_every_writes_every_kth_step_to_the_history(tmp_path):
    r = train.fit(tiny(max_steps=5, eval_every=0, log_every=2), out_dir=tmp_path, progress=False)
    assert [s["step"] for s in r["history"]["steps"]] == [2, 4]
    assert json.loads((tmp_path / "history.json").read_text())["steps"] == r["history"]["steps"]


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


def test_checkpoint_that_could_run_code_is_refused(tmp_path):
    path = tmp_path / "evil.pt"
    torch.save({"format": train.CHECKPOINT_FORMAT, "x": _Evil()}, path)
    with pytest.raises(train.CheckpointError, match="weights_only"):
        train.load_checkpoint(path)
    torch.save({"weights": torch.zeros(2)}, path)
    with pytest.raises(train.CheckpointError, match="not an rgsiam checkpoint"):
        train.load_checkpoint(path)


@pytest.mark.parametrize("schedule", ["constant", "cosine"])
def test_resume_reproduces_uninterrupted_losses(tmp_path, schedule):
    """Stop after 4 steps (mid-epoch), resume, and get exactly the losses (and lrs) of one uninterrupted run."""
    cfg = tiny(epochs=3, pairs="random", eval_every=1, schedule=schedule)
    full = train.fit(cfg, out_dir=tmp_path / "full", progress=False)
    n = full["metrics"]["steps"]
    assert n >= 6
    train.fit(cfg.replace(max_steps=4), out_dir=tmp_path / "cut", progress=False)
    resumed = train.fit(cfg, out_dir=tmp_path / "cut", resume=True, progress=False)
    a = [(s["step"], s["lr"], s["total"], s["L_metric"], s["s_q"]) for s in full["history"]["steps"]]
    b = [(s["step"], s["lr"], s["total"], s["L_metric"], s["s_q"]) for s in resumed["history"]["steps"]]
    assert a == b  # bit-identical on the CPU
    lrs = [s["lr"] for s in full["history"]["steps"]]
    if schedule == "cosine":  # lr_k = lr (1 + cos(pi k / total)) / 2 for the k-th optimiser step, k = 0 .. n-1
        assert lrs == pytest.approx([cfg.lr * (1 + math.cos(math.pi * k / n)) / 2 for k in range(n)], rel=1e-12)
    else:
        assert lrs == [cfg.lr] * n
    assert resumed["metrics"] == full["metrics"] | {"train_seconds": resumed["metrics"]["train_seconds"]}
    for (k, v), w in zip(full["model"].state_dict().items(), resumed["model"].state_dict().values()):
        assert torch.equal(v, w), k


def _assert_same_run(resumed: dict, full: dict) -> None:
    """A resumed run is the uninterrupted one: every logged step (but its seconds), every evaluation, every
    weight and buffer."""
    untimed = lambda rows: [{k: v for k, v in r.items() if k != "seconds"} for r in rows]  # noqa: E731
    assert untimed(resumed["history"]["steps"]) == untimed(full["history"]["steps"])
    assert resumed["history"]["evals"] == full["history"]["evals"]
    for (k, v), w in zip(full["model"].state_dict().items(), resumed["model"].state_dict().values()):
        assert torch.equal(v, w), k


@pytest.fixture
def python_sigint():
    """Python's own SIGINT handler during the test, also where the suite was started with SIGINT ignored
    (``nohup pytest ... &``: a background job inherits SIG_IGN, and no KeyboardInterrupt would be raised)."""
    import signal

    prev = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, prev)


@pytest.mark.parametrize("where, saved_step", [("forward", 4), ("loading", 3)])
def test_ctrl_c_then_resume_reproduces_uninterrupted_run(tmp_path, monkeypatch, python_sigint, where, saved_step):
    """A real SIGINT during step 4. In its forward pass (BatchNorm statistics already updated) the step is finished
    first and last.pt holds step 4; while its batch is loading (crops already drawn) last.pt holds step 3 with the
    RNG state of right after step 3. Either way --resume gives exactly the uninterrupted run: every logged step,
    every evaluation, every weight and buffer."""
    import signal

    from rgsiam.data import PairDataset

    cfg = tiny(epochs=2, pairs="random", eval_every=1)
    full = train.fit(cfg, out_dir=tmp_path / "full", progress=False)
    calls = {"n": 0}
    if where == "forward":
        orig, target = RGSiamLoss.forward, (RGSiamLoss, "forward")
        at = 4  # the 4th loss call is step 4
    else:
        orig, target = PairDataset.__getitem__, (PairDataset, "__getitem__")
        at = 3 * cfg.batch_size + 2  # the 3rd item of step 4's batch

    def interrupting(self, *args):
        calls["n"] += 1
        if calls["n"] == at:
            if where == "loading":
                torch.rand(100)  # as the rest of the batch would: the resumed run must not see these draws
            os.kill(os.getpid(), signal.SIGINT)
        return orig(self, *args)

    monkeypatch.setattr(*target, interrupting)
    with pytest.raises(KeyboardInterrupt):
        train.fit(cfg, out_dir=tmp_path / "cut", progress=False)
    monkeypatch.setattr(*target, orig)
    assert train.load_checkpoint(tmp_path / "cut" / "last.pt")[2]["step"] == saved_step
    resumed = train.fit(cfg, out_dir=tmp_path / "cut", resume=True, progress=False)
    _assert_same_run(resumed, full)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # fit put the usual handler back


def test_a_second_ctrl_c_inside_a_step_saves_nothing_and_resume_reproduces_the_run(tmp_path, monkeypatch,
                                                                                    capsys):
    """A second Ctrl-C raises inside the step, after its optimiser update but before its counters: that state is
    inconsistent, so last.pt keeps its last save (it had been overwritten with the updated weights and the old
    step number, and --resume then trained another model)."""
    cfg = tiny(epochs=2, pairs="random", eval_every=1)
    full = train.fit(cfg, out_dir=tmp_path / "full", progress=False)
    real, calls = train._train_step, {"n": 0}

    def cut_after_the_update(run, batch):
        out = real(run, batch)
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt  # as DeferInterrupt's handler does on a second Ctrl-C
        return out

    monkeypatch.setattr(train, "_train_step", cut_after_the_update)
    with pytest.raises(KeyboardInterrupt):
        train.fit(cfg, out_dir=tmp_path / "cut", progress=False)
    monkeypatch.setattr(train, "_train_step", real)
    assert "interrupted inside step 4" in capsys.readouterr().err
    last = tmp_path / "cut" / "last.pt"
    assert not last.exists() or train.load_checkpoint(last)[2]["step"] < 4
    resumed = train.fit(cfg, out_dir=tmp_path / "cut", resume=last.exists(), progress=False)
    _assert_same_run(resumed, full)


def test_ctrl_c_in_an_epochs_last_cached_step_then_resume_ends_that_epoch(tmp_path, monkeypatch, python_sigint):
    """A SIGINT during the last step of epoch 0 of a cached run (``stem_crops``): the step completes, last.pt holds
    the whole epoch (epoch_step == steps per epoch) without its end, and --resume must train no empty batch (a
    batch of 0 pairs has a NaN loss) but validate and go on exactly as the uninterrupted run."""
    import signal

    cfg = tiny(epochs=2, eval_every=1, pretrained=True, freeze_blocks=1, stem_crops=2)
    full = train.fit(cfg, out_dir=tmp_path / "full", progress=False)
    per_epoch = full["metrics"]["steps"] // cfg.epochs
    orig, calls = RGSiamLoss.forward, {"n": 0}

    def interrupting(self, *args):
        calls["n"] += 1
        if calls["n"] == per_epoch:
            os.kill(os.getpid(), signal.SIGINT)
        return orig(self, *args)

    monkeypatch.setattr(RGSiamLoss, "forward", interrupting)
    with pytest.raises(KeyboardInterrupt):
        train.fit(cfg, out_dir=tmp_path / "cut", progress=False)
    monkeypatch.setattr(RGSiamLoss, "forward", orig)
    saved = train.load_checkpoint(tmp_path / "cut" / "last.pt")[2]
    assert (saved["epoch"], saved["epoch_step"], saved["step"]) == (0, per_epoch, per_epoch)
    resumed = train.fit(cfg, out_dir=tmp_path / "cut", resume=True, progress=False)
    _assert_same_run(resumed, full)


def test_resume_edge_cases(tmp_path, monkeypatch):
    cfg = tiny(max_steps=4, eval_every=0)
    with pytest.raises(ValueError, match="needs out_dir"):
        train.fit(cfg, resume=True, progress=False)
    first = train.fit(cfg, out_dir=tmp_path / "run", resume=True, progress=False)  # no last.pt yet: a fresh start
    assert first["metrics"]["steps"] == 4
    # resuming a finished run trains nothing and reports the same metrics
    calls = {"n": 0}
    orig = RGSiamLoss.forward

    def counting(self, *a):
        calls["n"] += 1
        return orig(self, *a)

    monkeypatch.setattr(RGSiamLoss, "forward", counting)
    again = train.fit(cfg, out_dir=tmp_path / "run", resume=True, progress=False)
    assert calls["n"] == 0 and again["metrics"]["median_pos"] == first["metrics"]["median_pos"]
    # a longer budget continues from the saved step
    longer = train.fit(cfg.replace(max_steps=6), out_dir=tmp_path / "run", resume=True, progress=False)
    assert calls["n"] == 2 and longer["metrics"]["steps"] == 6
    assert [s["step"] for s in longer["history"]["steps"]] == list(range(1, 7))


def test_nan_loss_stops_with_message_and_keeps_last_good(tmp_path, monkeypatch):
    cfg = tiny(epochs=3)
    orig = RGSiamLoss.forward
    calls = {"n": 0}
    from rgsiam.data import PairDataset

    steps_per_epoch = math.ceil(len(PairDataset(train.build_datasets(cfg)[0])) / cfg.batch_size)

    def poisoned(self, out, batch):
        calls["n"] += 1
        total, parts = orig(self, out, batch)
        if calls["n"] == steps_per_epoch + 2:  # second step of the second epoch
            return total * float("nan"), dict(parts, total=float("nan"))
        return total, parts

    monkeypatch.setattr(RGSiamLoss, "forward", poisoned)
    with pytest.raises(train.NonFiniteLossError, match="loss is nan at epoch 1"):
        train.fit(cfg, out_dir=tmp_path, progress=False)
    state = torch.load(tmp_path / "last.pt", weights_only=True)  # intact, from the end of epoch 0
    assert state["epoch"] == 1 and state["step"] == steps_per_epoch and state["epoch_step"] == 0
    assert not list(tmp_path.glob(".*tmp"))


def test_nan_message_names_only_what_exists(tmp_path, monkeypatch):
    """A NaN in the first epoch: no last.pt yet, so the message names none; amp off, so it does not suggest
    --amp off. With amp on (bf16), it does."""
    orig = RGSiamLoss.forward

    def poisoned(self, out, batch):
        total, parts = orig(self, out, batch)
        return total * float("nan"), dict(parts, total=float("nan"))

    monkeypatch.setattr(RGSiamLoss, "forward", poisoned)
    with pytest.raises(train.NonFiniteLossError) as err:
        train.fit(tiny(epochs=1, amp="off"), out_dir=tmp_path / "off", progress=False)
    msg = str(err.value)
    assert "epoch 0, step 1" in msg and "last.pt" not in msg and "--amp off" not in msg, msg
    assert not (tmp_path / "off" / "last.pt").exists()
    with pytest.raises(train.NonFiniteLossError, match="or --amp off"):
        train.fit(tiny(epochs=1, amp="bf16"), progress=False)


def test_resume_with_more_epochs_follows_the_new_curve_from_its_first_step(tmp_path):
    """A finished 1-epoch cosine run ends at lr 0; resumed with epochs=3, its first new step takes the 3-epoch
    curve's lr at that step (build_scheduler's docstring), not the 0 the optimiser was saved with."""
    from rgsiam.build import _cosine

    cfg = tiny(epochs=1, eval_every=0)
    first = train.fit(cfg, out_dir=tmp_path, progress=False)
    n = first["metrics"]["steps"]
    longer = train.fit(cfg.replace(epochs=3), out_dir=tmp_path, resume=True, progress=False)
    steps = longer["history"]["steps"]
    assert len(steps) == 3 * n and [s["step"] for s in steps[:n + 1]] == list(range(1, n + 2))
    for k in (n, n + 1, 2 * n):  # the resumed steps' lr: step k + 1 trains at the curve's value at k
        assert steps[k]["lr"] == pytest.approx(cfg.lr * _cosine(k, 3 * n), rel=1e-12), k
    assert steps[n - 1]["lr"] == pytest.approx(cfg.lr * _cosine(n - 1, n))  # the first run's own curve


def test_triplet_metric_feeds_a_negative_image(monkeypatch):
    sizes = []
    orig = SiameseNet.forward

    def spy(self, img, img_ref=None, img_neg=None):
        sizes.append((img.shape[0], None if img_neg is None else img_neg.shape[0]))
        return orig(self, img, img_ref, img_neg)

    monkeypatch.setattr(SiameseNet, "forward", spy)
    cfg = tiny(max_steps=2, metric="triplet", eval_every=0)
    r = train.fit(cfg, progress=False)
    assert sizes[:2] == [(cfg.batch_size, cfg.batch_size)] * 2  # three streams in both training steps
    assert r["history"]["steps"][-1]["L_metric"] > 0 and r["out_dir"] is None


def _probes(monkeypatch, cuda=False, mps=False, onednn=True, flags=(), cuda_bf16=False):
    """Set every probe rgsiam.runtime reads to a known answer: CUDA, MPS, the build's oneDNN bf16 kernels, the
    CPU flags and the GPU's native bf16."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2 if cuda else 0)
    monkeypatch.setattr(torch.backends.mps, "is_available", lambda: mps)
    if isinstance(onednn, Exception):
        def probe():
            raise onednn
    else:
        def probe():
            return onednn
    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", probe)
    monkeypatch.setattr(runtime, "cpu_info", lambda: {"model": "test", "flags": set(flags)})
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda including_emulation=True, device=None:
                        cuda_bf16 and not including_emulation)


@pytest.mark.parametrize("cuda, mps, want", [(True, True, "cuda"), (True, False, "cuda"), (False, True, "mps"),
                                             (False, False, "cpu")])
def test_auto_device_is_cuda_then_mps_then_cpu(monkeypatch, cuda, mps, want):
    _probes(monkeypatch, cuda=cuda, mps=mps)
    assert train.resolve_device("auto") == torch.device(want)
    assert train.resolve_device("cpu") == torch.device("cpu")  # an explicit device is obeyed
    for name, have in (("cuda", cuda), ("cuda:1", cuda), ("mps", mps)):
        if have:
            assert train.resolve_device(name) == torch.device(name)
        else:
            with pytest.raises(ValueError, match="not available"):
                train.resolve_device(name)
    with pytest.raises(ValueError, match="unknown device") as e:
        train.resolve_device("tpu")
    assert str(e.value) == "unknown device 'tpu': rgsiam runs on auto, cpu, cuda, cuda:N or mps"  # not torch's list
    if cuda:  # two GPUs: a third is refused here, not later inside torch with a traceback
        with pytest.raises(ValueError, match=r"has 2 CUDA device\(s\): cuda:0 to cuda:1"):
            train.resolve_device("cuda:2")


@pytest.mark.parametrize("onednn, flags, native", [
    (True, {"avx512_bf16"}, True), (True, {"amx_bf16", "amx_tile"}, True), (True, {"avx2", "avx512f"}, False),
    (False, {"avx512_bf16", "amx_bf16"}, False),  # the CPU has it, the build's oneDNN has no bf16 kernels
    (RuntimeError("no mkldnn"), {"avx512_bf16"}, False),  # a build without the probe
])
def test_cpu_bf16_needs_the_flags_and_onednn(monkeypatch, onednn, flags, native):
    _probes(monkeypatch, onednn=onednn, flags=flags)
    cpu = torch.device("cpu")
    assert runtime.cpu_has_native_bf16() is native and train.resolve_amp("auto", cpu) is native
    assert train.resolve_amp("off", cpu) is False and train.resolve_amp("bf16", cpu) is True  # obeyed
    assert train.resolve_channels_last(None, cpu, native) is native  # NHWC on the CPU only with bf16


@pytest.mark.parametrize("cuda_bf16", [True, False])
def test_gpu_bf16_and_channels_last(monkeypatch, cuda_bf16):
    _probes(monkeypatch, cuda=True, flags={"avx512_bf16"}, cuda_bf16=cuda_bf16)  # the host CPU's bf16 is moot
    gpu, mps = torch.device("cuda"), torch.device("mps")
    assert train.resolve_amp("auto", gpu) is cuda_bf16  # native bf16 only, emulation does not count
    assert train.resolve_amp("auto", mps) is False and train.resolve_amp("bf16", mps) is True
    assert train.resolve_amp("off", gpu) is False
    assert train.resolve_channels_last(None, gpu, False) is True  # NHWC on CUDA, with or without bf16
    assert train.resolve_channels_last(None, mps, True) is False
    assert train.resolve_channels_last(False, gpu, True) is False and train.resolve_channels_last(True, mps, False)


def test_cpu_info_reads_model_and_flags():
    info = runtime.cpu_info()
    assert isinstance(info["model"], str) and info["model"] and isinstance(info["flags"], set)
    if os.path.exists("/proc/cpuinfo"):
        text = open("/proc/cpuinfo").read()
        assert info["model"] in text and all(f in text for f in info["flags"])


def test_usable_cores_counts_the_affinity_mask_not_the_machine(monkeypatch):
    """A container or ``taskset`` may give a process fewer cores than the machine has (``os.cpu_count``)."""
    from rgsiam import ablate
    from rgsiam.data import synthetic

    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 3}, raising=False)
    assert runtime.usable_cores() == 2 and synthetic._usable_cores() == 2
    assert ablate.machine_meta()["cores"] == 2  # what a results file records of the machine
    monkeypatch.delattr(os, "sched_getaffinity", raising=False)  # macOS, Windows
    assert runtime.usable_cores() == 64


@pytest.mark.parametrize("native, emulated, want", [(True, True, True), (False, True, False), (False, False, False)])
def test_auto_bf16_on_cuda_needs_native_support(monkeypatch, native, emulated, want):
    """A pre-Ampere GPU emulates bf16 (slower than float32): "auto" must only count native support."""
    monkeypatch.setattr(torch.cuda, "is_bf16_supported",
                        lambda including_emulation=True: native or (emulated and including_emulation))
    assert train.resolve_amp("auto", torch.device("cuda")) is want
    if native or emulated:
        assert train.resolve_amp("bf16", torch.device("cuda")) is True  # emulated: slow, but asked for
    else:  # autocast would fail inside the first step with a RuntimeError and a traceback
        with pytest.raises(ValueError, match="cannot run bfloat16; use --amp off"):
            train.resolve_amp("bf16", torch.device("cuda"))


def test_loss_parts_are_floats_logged_before_the_step():
    """RGSiamLoss returns its parts as floats (the API contract: for logging); the history holds the values of
    the forward pass: s_x, s_q as they were before Adam changed them, so step 1 logs the initial values."""
    from rgsiam.data import PairDataset

    cfg = tiny(max_steps=2, eval_every=0)
    model, loss_fn = train.build_model(cfg).train(), train.build_loss(cfg)
    pairs = PairDataset(train.build_datasets(cfg)[0])
    batch = torch.utils.data.default_collate([pairs[i] for i in range(4)])
    total, parts = loss_fn(model(batch["image"], batch["image_ref"]), batch)
    assert all(type(v) is float for v in parts.values())
    assert parts["total"] == total.item() and total.requires_grad
    out = model.eval()(batch["image"], batch["image_ref"])  # eval: no dropout, so both calls see one output
    _, parts_eval = loss_fn(out, batch)
    L_Gx, L_Gq = global_loss(torch.cat((out.cur.x, out.ref.x)), torch.cat((out.cur.q, out.ref.q)),
                             torch.cat((batch["x"], batch["x_ref"])), torch.cat((batch["q"], batch["q_ref"])))
    assert (parts_eval["L_Gx"], parts_eval["L_Gq"]) == (L_Gx.item(), L_Gq.item())
    run = train.fit(cfg, progress=False)
    first, second = run["history"]["steps"]
    assert (first["s_x"], first["s_q"]) == (cfg.s_x, cfg.s_q) and second["s_x"] != cfg.s_x
    assert all(type(v) is float for k, v in first.items() if k not in ("step", "epoch"))


@pytest.mark.parametrize("terms, unused", [("G+C+R+M", False), ("G+R", False), ("C+R", False), ("G", True),
                                           ("G+C+M", True), ("R", True), ("R+M", True)])
def test_ddp_knows_which_terms_leave_parameters_without_gradient(terms, unused):
    from rgsiam.losses import parse_terms

    assert train.has_unused_parameters(parse_terms(terms)) is unused
    # check against autograd: which parameters get no gradient from a real loss with these terms
    cfg = tiny(terms=terms)
    model, loss_fn = train.build_model(cfg).train(), train.build_loss(cfg)
    g = torch.Generator().manual_seed(0)
    img, ref = torch.randn(4, 3, 32, 32, generator=g), torch.randn(4, 3, 32, 32, generator=g)
    q = torch.nn.functional.normalize(torch.randn(4, 4, generator=g), dim=-1).abs()
    batch = dict(x=torch.randn(4, 3, generator=g), q=q, x_ref=torch.randn(4, 3, generator=g), q_ref=q.flip(0),
                 x_rel=torch.randn(4, 3, generator=g), q_rel=q)
    total, _ = loss_fn(model(img, ref), batch)
    total.backward()
    assert any(p.grad is None for p in model.parameters()) is unused


def test_epoch_sampler_splits_ranks_and_skips():
    full = list(train.EpochSampler(10, seed=1, epoch=2))
    assert sorted(full) == list(range(10)) and full != list(train.EpochSampler(10, seed=1, epoch=3))
    r0, r1 = list(train.EpochSampler(10, 1, 2, 0, 2)), list(train.EpochSampler(10, 1, 2, 1, 2))
    assert len(r0) == len(r1) == 5 and sorted(r0 + r1) == list(range(10))
    assert list(train.EpochSampler(10, 1, 2, skip=4)) == full[4:]
    # n not a multiple of world: padded like DistributedSampler, every index seen, equal shares
    a, b = list(train.EpochSampler(11, 1, 2, 0, 2)), list(train.EpochSampler(11, 1, 2, 1, 2))
    assert len(a) == len(b) == 6 and set(a + b) == set(range(11))


def test_rank_seed_depends_on_seed_rank_and_step_alone_and_rank_0_keeps_its_stream():
    seeds = {rng.rank_seed(s, r, k) for s in (0, 1) for r in (1, 2) for k in range(50)}
    assert len(seeds) == 200 and all(0 <= x < 2**32 for x in seeds)
    assert rng.rank_seed(3, 1, 7) == rng.rank_seed(3, 1, 7)
    saved = rng.rng_state()
    try:
        rng.seed_everything(5)
        before = rng.rng_state()
        rng.reseed_rank(5, 0, 9)  # rank 0: nothing changes
        after = rng.rng_state()
        assert torch.equal(after["torch"], before["torch"]) and after["python"] == before["python"]
        rng.reseed_rank(5, 1, 9)
        a = (torch.rand(3), np.random.rand(), random.random())
        rng.reseed_rank(5, 1, 9)
        assert torch.equal(torch.rand(3), a[0]) and (np.random.rand(), random.random()) == a[1:]
    finally:
        rng.set_rng_state(saved)


def _state_digest() -> str:
    import hashlib

    return hashlib.sha1(torch.get_rng_state().numpy().tobytes()).hexdigest()


def _ddp_worker(rank, init_file, out, terms):
    """One rank. rgsiam.distributed.setup joins the group itself (``init_process_group`` with torchrun's env://
    rendezvous); here that call gets a file:// rendezvous in the test's tmp dir instead, so no TCP port is bound,
    released and raced for."""
    import torch.distributed as dist

    torch.set_num_threads(1)
    os.environ.update(RANK=str(rank), WORLD_SIZE="2", LOCAL_RANK=str(rank))
    real, backends = dist.init_process_group, []

    def init_process_group(backend=None, **kw):
        backends.append(backend)
        return real(backend, init_method=f"file://{init_file}", rank=rank, world_size=2, **kw)

    dist.init_process_group = init_process_group
    reseed, states = train.reseed_rank, []

    def recording(seed, rank_, step):  # the torch state each step starts from, after the rank's reseed
        reseed(seed, rank_, step)
        states.append([step, _state_digest()])

    train.reseed_rank = recording
    r = train.fit(tiny(max_steps=3, eval_every=0, terms=terms), out_dir=out, progress=False)
    with open(os.path.join(out, f"states{rank}.json"), "w") as f:
        json.dump(states, f)
    assert backends == ["gloo"] and not dist.is_initialized()  # setup created the group, teardown destroyed it
    params = {k: v.detach() for k, v in r["model"].named_parameters()}
    params.update({f"loss.{k}": v.detach() for k, v in r["loss_fn"].named_parameters()})
    torch.save(params, os.path.join(out, f"rank{rank}.pt"))


@pytest.mark.parametrize("terms", ["G+C+R+M", "G+C"])  # every head used; the RPRU unused (find_unused_parameters)
def test_ddp_two_cpu_ranks_end_with_identical_weights(tmp_path, terms):
    import torch.multiprocessing as mp

    train.build_datasets(tiny())  # generate the scene once, before two processes race for it
    (tmp_path / "rendezvous").mkdir()
    mp.spawn(_ddp_worker, args=(str(tmp_path / "rendezvous" / "file"), str(tmp_path), terms), nprocs=2)
    a, b = (torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in (0, 1))
    assert a.keys() == b.keys() and "loss.weighting.s_x" in a
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert a["loss.weighting.s_x"] != 0.0  # the learned weights moved (their gradients are averaged too)
    last = torch.load(tmp_path / "last.pt", weights_only=True)
    assert last["step"] == 3 and last["world"] == 2  # written by rank 0
    # the ranks draw different crops and dropout masks: rank 1 starts every step from its own (seed, rank, step)
    # stream, so that a resume redraws it exactly; rank 0 keeps the run's seeded stream
    # (step 2 twice: the end of step 2 and the loader of epoch 1, two steps an epoch per rank here)
    s0, s1 = (json.loads((tmp_path / f"states{r}.json").read_text()) for r in (0, 1))
    assert [s for s, _ in s0] == [s for s, _ in s1] == [0, 1, 2, 2, 3]
    assert all(a != b for (_, a), (_, b) in zip(s0, s1))
    with torch.random.fork_rng():
        want = {}
        for step in range(4):
            torch.manual_seed(rng.rank_seed(0, 1, step))
            want[step] = _state_digest()
    assert [d for _, d in s1] == [want[s] for s, _ in s1]


def test_resuming_with_another_number_of_processes_is_refused(tmp_path):
    """A checkpoint names the number of processes that wrote it; resuming with another is refused in one line
    (the steps per epoch, the schedule and the pairs already seen depend on it). One without the field (written
    before it existed) resumes as before."""
    cfg = tiny(epochs=2, max_steps=2, eval_every=0)
    train.fit(cfg, out_dir=tmp_path, progress=False)
    last = torch.load(tmp_path / "last.pt", weights_only=True)
    assert last["world"] == 1
    train.save_checkpoint(tmp_path / "last.pt", *_parts(last, cfg), **{**_state(last), "world": 2})
    with pytest.raises(train.CheckpointError, match=r"2 process\(es\), this one has 1.*nproc_per_node=2"):
        train.fit(cfg.replace(max_steps=3), out_dir=tmp_path, resume=True, progress=False)
    state = _state(last)
    del state["world"]
    train.save_checkpoint(tmp_path / "last.pt", *_parts(last, cfg), **state)
    assert train.fit(cfg.replace(max_steps=3), out_dir=tmp_path, resume=True, progress=False)["metrics"]["steps"] == 3


def _parts(ckpt, cfg):
    """(model, optimizer, loss_fn, cfg) rebuilt from a checkpoint, for save_checkpoint."""
    model, loss_fn = train.build_model(cfg.replace(pretrained=False)), train.build_loss(cfg)
    model.load_state_dict(ckpt["model"])
    loss_fn.load_state_dict(ckpt["loss_fn"])
    optimizer = train.build_optimizer(cfg, model, loss_fn)
    optimizer.load_state_dict(ckpt["optimizer"])
    return model, optimizer, loss_fn, cfg


def _state(ckpt):
    """The keys fit adds to a checkpoint (and its rng), to write it again."""
    skip = ("format", "torch_version", "config", "model", "optimizer", "loss_fn")
    return {k: v for k, v in ckpt.items() if k not in skip}


def test_ctrl_c_during_validation_then_resume_validates_that_epoch(tmp_path, monkeypatch):
    """A Ctrl-C while epoch 1's validation runs saves last.pt at the end of epoch 1 without that evaluation; the
    resumed run must do it before training on, so that its evaluations, best.pt and weights are those of the
    uninterrupted run."""
    cfg = tiny(epochs=3, eval_every=1)
    full = train.fit(cfg, out_dir=tmp_path / "full", progress=False)
    assert [e["epoch"] for e in full["history"]["evals"]] == [1, 2, 3]
    orig = train._summary

    def interrupted(run, dataset):
        if dataset is run.splits.val:
            raise KeyboardInterrupt
        return orig(run, dataset)

    monkeypatch.setattr(train, "_summary", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train.fit(cfg, out_dir=tmp_path / "cut", progress=False)
    monkeypatch.setattr(train, "_summary", orig)
    saved = train.load_checkpoint(tmp_path / "cut" / "last.pt")[2]
    assert saved["epoch"] == 1 and saved["history"]["evals"] == []
    resumed = train.fit(cfg, out_dir=tmp_path / "cut", resume=True, progress=False)
    assert resumed["history"]["evals"] == full["history"]["evals"]
    best = [torch.load(d / "best.pt", weights_only=False) for d in (tmp_path / "full", tmp_path / "cut")]
    assert best[0]["step"] == best[1]["step"]
    for (k, v), w in zip(best[0]["model"].items(), best[1]["model"].values()):
        assert torch.equal(v, w), k
    for (k, v), w in zip(full["model"].state_dict().items(), resumed["model"].state_dict().values()):
        assert torch.equal(v, w), k


def test_a_fresh_start_clears_an_earlier_runs_selection_and_result(tmp_path):
    """A run without validation selects nothing: a best.pt or metrics.json left in its folder by an earlier run
    must not survive its fresh start (the folder would show another run's selection)."""
    for name in ("best.pt", "metrics.json"):
        (tmp_path / name).write_text("an earlier run's")
    train.fit(tiny(max_steps=1, eval_every=0, val_sequences=()), out_dir=tmp_path, progress=False)
    assert not (tmp_path / "best.pt").exists()
    assert json.loads((tmp_path / "metrics.json").read_text())["steps"] == 1


def test_resuming_does_not_build_pretrained_weights_it_overwrites(tmp_path, monkeypatch):
    """Only a fresh start builds the pretrained initialisation (for a ResNet, an ImageNet download); a resumed
    run takes every weight from last.pt."""
    built = []
    real = train.build_model

    def recording(cfg):
        built.append(cfg.pretrained)
        return real(cfg)

    monkeypatch.setattr(train, "build_model", recording)
    cfg = tiny(max_steps=2, eval_every=0)
    assert cfg.pretrained
    first = train.fit(cfg, out_dir=tmp_path, progress=False)
    longer = train.fit(cfg.replace(max_steps=3), out_dir=tmp_path, resume=True, progress=False)
    assert built == [True, False] and longer["metrics"]["steps"] == 3
    plain = train.fit(cfg.replace(max_steps=3), progress=False)
    assert longer["metrics"]["median_pos"] == plain["metrics"]["median_pos"] != first["metrics"]["median_pos"]


def test_all_finite_reads_the_host_value_and_asks_the_other_ranks(monkeypatch):
    """One rank: the float decides, no device work. Several: a rank whose loss is finite still stops when
    another rank's is not (the all-reduce takes the minimum of the flags)."""
    import torch.distributed as tdist

    from rgsiam import distributed

    assert distributed.all_finite(1.5, world=1)
    assert not distributed.all_finite(float("nan"), world=1) and not distributed.all_finite(float("inf"), world=1)
    seen = []

    def other_rank_diverged(flag, op):
        seen.append((flag.tolist(), op))
        flag.zero_()

    monkeypatch.setattr(tdist, "all_reduce", other_rank_diverged)
    assert not distributed.all_finite(1.5, world=2)
    assert seen == [([1.0], tdist.ReduceOp.MIN)]
    monkeypatch.setattr(tdist, "all_reduce", lambda flag, op: None)  # every rank finite
    assert distributed.all_finite(1.5, world=2)


def test_resuming_on_changed_data_is_refused(tmp_path):
    train.fit(tiny(max_steps=2, eval_every=0), out_dir=tmp_path, progress=False)
    ckpt = train.read_checkpoint(tmp_path / "last.pt")
    assert ckpt["pairs"] == 40  # the tiny scene's training part: 40 frames of sequence 1
    ckpt["pairs"] = 46  # as if the dataset folder had gained six frames since
    torch.save(ckpt, tmp_path / "last.pt")
    with pytest.raises(train.CheckpointError, match=r"trained on 46 training pairs; the training part now gives 40: "
                                                     r"the data changed"):
        train.fit(tiny(max_steps=4, eval_every=0), out_dir=tmp_path, resume=True, progress=False)


def test_resuming_with_a_smaller_limit_says_the_run_is_past_it(tmp_path, capsys):
    train.fit(tiny(max_steps=6, eval_every=0), out_dir=tmp_path, progress=False)
    capsys.readouterr()
    r = train.fit(tiny(max_steps=4, eval_every=0), out_dir=tmp_path, resume=True, progress=False)
    assert r["metrics"]["steps"] == 6  # nothing is undone
    err = capsys.readouterr().err
    assert "already trained 6 steps (" in err and "past the 4 steps asked for: nothing more is trained" in err
    # and the folder still says what the run was: a later plain resume or demo check reads its own settings
    assert Config.from_json(tmp_path / "config.json").max_steps == 6
    assert train.read_checkpoint(tmp_path / "last.pt")["config"]["max_steps"] == 6
    again = train.fit(tiny(max_steps=6, eval_every=0), out_dir=tmp_path, resume=True, progress=False)
    assert again["metrics"] == r["metrics"]


@pytest.mark.parametrize("amp", [False, True])
def test_trainstep_runs_the_model_under_bf16_autocast_when_asked(amp):
    from torch import nn

    from rgsiam.step import TrainStep
    seen = []

    class Spy(nn.Module):
        def forward(self, a, b, c=None):
            seen.append((torch.is_autocast_enabled("cpu"), torch.get_autocast_dtype("cpu")))
            return a

    class Loss(nn.Module):
        def forward(self, out, batch):
            seen.append(("loss", torch.is_autocast_enabled("cpu")))
            return torch.zeros(()), {}

    TrainStep(Spy(), Loss(), "cpu", amp=amp)({"image": torch.zeros(1), "image_ref": torch.zeros(1)})
    assert seen[0][0] is amp and (not amp or seen[0][1] == torch.bfloat16)
    assert seen[1] == ("loss", False)  # only the network runs in bf16: the loss reads float32 outputs


def test_load_checkpoint_rebuilds_the_model_without_pretrained_weights(tmp_path, monkeypatch):
    import rgsiam.checkpoint as C
    from rgsiam.build import build_loss, build_model
    from rgsiam.config import Config
    cfg = Config.preset("tiny", device="cpu")
    assert cfg.pretrained  # the tiny preset starts from shipped weights
    model = build_model(cfg)
    C.save_checkpoint(tmp_path / "c.pt", model, None, build_loss(cfg), cfg)
    built = []
    real = C.build_model
    monkeypatch.setattr(C, "build_model", lambda c: built.append(c) or real(c))
    C.load_checkpoint(tmp_path / "c.pt")
    assert [(c.pretrained, c.weights_path) for c in built] == [(False, None)]


def test_build_model_passes_pool_and_dropout():
    from rgsiam.build import build_model
    from rgsiam.config import Config
    m = build_model(Config.preset("tiny", device="cpu", pool=2, dropout=0.3, pretrained=False))
    assert m.feat_dim == 256 * 2 * 2 and m.backbone.pool.output_size == 2
    assert m.gpru.drop.p == 0.3 and m.rpru.drop.p == 0.3


def test_the_cosine_schedule_stays_at_zero_past_its_end():
    from rgsiam.build import _cosine
    assert _cosine(10, 10) == pytest.approx(0.0, abs=1e-15)
    assert _cosine(15, 10) == pytest.approx(0.0, abs=1e-15) and _cosine(20, 10) == pytest.approx(0.0, abs=1e-15)


def test_setup_on_cuda_joins_with_nccl_on_the_local_rank(monkeypatch):
    """Several GPUs per node: NCCL, and the GPU of LOCAL_RANK (the global RANK of a second node's process names a
    GPU its machine may not have)."""
    import torch.distributed as tdist

    from rgsiam import distributed

    monkeypatch.setenv("WORLD_SIZE", "4")
    monkeypatch.setenv("RANK", "3")
    monkeypatch.setenv("LOCAL_RANK", "1")
    calls = []
    monkeypatch.setattr(distributed, "resolve_device", lambda name: torch.device("cuda"))
    monkeypatch.setattr(tdist, "is_initialized", lambda: False)
    monkeypatch.setattr(tdist, "init_process_group", lambda backend=None, **kw: calls.append(("init", backend)))
    monkeypatch.setattr(tdist, "get_rank", lambda: 3)
    monkeypatch.setattr(tdist, "get_world_size", lambda: 4)
    monkeypatch.setattr(torch.cuda, "set_device", lambda d: calls.append(("device", d)))
    assert distributed.setup("cuda") == (3, 4, torch.device("cuda", 1), True)
    assert calls == [("init", "nccl"), ("device", 1)]
