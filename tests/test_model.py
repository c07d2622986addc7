"""SiameseNet: shapes for every backbone, weight sharing, one backbone call per pair, eval-mode stream equality,
RPRU width, weights loading and the offline error for ImageNet weights."""

import pytest
import torch
from torch import nn

from rgsiam.geometry import qconj
from rgsiam.model import BACKBONES, CompactCNN, PairOut, PoseOut, SiameseNet, count_parameters

FEAT = {"resnet50": 2048, "resnet34": 512, "resnet18": 512, "compact": 256}


@pytest.mark.parametrize("backbone", BACKBONES)
def test_shapes_every_backbone(backbone):
    m = SiameseNet(backbone)
    img, ref = torch.randn(2, 3, 64, 64), torch.randn(2, 3, 64, 64)
    one = m(img)
    assert isinstance(one, PoseOut)
    assert one.x.shape == (2, 3) and one.q.shape == (2, 4) and one.feat.shape == (2, FEAT[backbone])
    pair = m(img, ref)
    assert isinstance(pair, PairOut) and pair.neg is None
    assert pair.x_rel.shape == (2, 3) and pair.q_rel.shape == (2, 4)
    assert pair.ref.feat.shape == (2, FEAT[backbone])
    assert m.feat_dim == FEAT[backbone]
    # the RPRU takes the concatenation of the two features
    assert m.rpru.fc.in_features == 2 * m.feat_dim and m.gpru.fc.in_features == m.feat_dim
    assert m.gpru.fc.out_features == 1024 and m.gpru.fc_x.out_features == 3 and m.gpru.fc_q.out_features == 4
    assert m.gpru.drop.p == 0.2


def test_one_parameter_set_and_both_streams_reach_it():
    m = SiameseNet("compact")
    img, ref = torch.randn(3, 3, 48, 48), torch.randn(3, 3, 48, 48)
    # in eval mode the reference stream is exactly the single-stream network applied to the reference image
    m.eval()
    with torch.no_grad():
        for a, b in zip(m(img, ref).ref, m(ref)):
            assert torch.allclose(a, b, atol=1e-5)
    m.train()
    w = m.backbone.features[0].weight
    # gradient from the current stream only, then from the reference stream only: both reach the same tensor
    grads = []
    for pick in ("cur", "ref"):
        m.zero_grad()
        out = m(img, ref)
        getattr(out, pick).x.sum().backward()
        grads.append(w.grad.clone())
    assert grads[0].abs().sum() > 0 and grads[1].abs().sum() > 0
    assert not torch.allclose(grads[0], grads[1])


def test_pair_is_one_backbone_call():
    m = SiameseNet("compact")
    calls = []
    m.backbone.register_forward_hook(lambda mod, inp, out: calls.append(inp[0].shape[0]))
    m(torch.randn(4, 3, 32, 32), torch.randn(4, 3, 32, 32))
    assert calls == [8]
    calls.clear()
    out = m(torch.randn(4, 3, 32, 32), torch.randn(4, 3, 32, 32), torch.randn(4, 3, 32, 32))
    assert calls == [12] and out.neg.feat.shape == (4, 256)


@pytest.mark.parametrize("backbone", ["compact", "resnet18"])
def test_eval_single_stream_equals_current_stream(backbone):
    m = SiameseNet(backbone)
    img, ref = torch.randn(3, 3, 64, 64), torch.randn(3, 3, 64, 64)
    # a few training steps so that BatchNorm running statistics are not the initial ones
    m.train()
    for _ in range(2):
        m(img, ref)
    m.eval()
    with torch.no_grad():
        single, pair = m(img), m(img, ref)
    for a, b in zip(single, pair.cur):
        assert torch.allclose(a, b, atol=1e-5)


def test_heads_run_in_float32_under_bf16_autocast():
    """Only the backbone is autocast: both pose units compute in float32 from the (bf16) features, so poses are
    not rounded to bf16's 8 significant bits; a GPRU call covers all streams at once."""
    m = SiameseNet("compact").eval()
    img, ref, neg = (torch.randn(2, 3, 32, 32) for _ in range(3))
    gpru_rows = []
    m.gpru.register_forward_hook(lambda mod, inp, out: gpru_rows.append((inp[0].shape[0], inp[0].dtype)))
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        pair, one = m(img, ref, neg), m(img)
    assert gpru_rows == [(6, torch.float32), (2, torch.float32)]
    for out in (pair.cur, pair.ref, pair.neg, one):
        assert out.x.dtype == out.q.dtype == out.feat.dtype == torch.float32
    assert pair.x_rel.dtype == pair.q_rel.dtype == torch.float32
    # the heads are exactly the float32 units applied to the (bf16-rounded) features
    x, q = m.gpru(one.feat)
    assert torch.equal(x, one.x) and torch.equal(q, one.q)
    assert torch.equal(one.feat, one.feat.bfloat16().float())  # the backbone itself did run in bf16
    xr, qr = m.rpru(torch.cat((pair.cur.feat, pair.ref.feat), 1))
    assert torch.equal(xr, pair.x_rel) and torch.equal(qr, pair.q_rel)


def test_xavier_initialised_heads():
    m = SiameseNet("compact")
    for lin in (m.gpru.fc, m.gpru.fc_x, m.gpru.fc_q, m.rpru.fc):
        fan_in, fan_out = lin.weight.shape[1], lin.weight.shape[0]
        bound = (6 / (fan_in + fan_out)) ** 0.5
        assert lin.weight.abs().max() <= bound + 1e-6 and lin.weight.abs().max() > 0.5 * bound
        assert torch.count_nonzero(lin.bias) == 0


def test_weights_path_loads_local_state_dict(tmp_path):
    import torchvision

    src = torchvision.models.resnet18(weights=None)
    path = tmp_path / "r18.pth"
    torch.save(src.state_dict(), path)
    m = SiameseNet("resnet18", weights_path=path)
    assert torch.equal(m.backbone.conv1.weight, src.conv1.weight)
    with pytest.raises(ValueError, match="does not fit"):
        SiameseNet("resnet50", weights_path=path)
    with pytest.raises(FileNotFoundError, match=r"\(--weights\) .*missing.pth does not exist"):
        SiameseNet("resnet18", weights_path=tmp_path / "missing.pth")
    with pytest.raises(IsADirectoryError, match="is a folder; give the weights file in it"):  # not "does not exist"
        SiameseNet("resnet18", weights_path=tmp_path)


def test_a_config_with_weights_path_loads_the_file_whatever_pretrained_says(tmp_path):
    """As Config documents: ``weights_path`` replaces the shipped weights, with ``pretrained`` True or False."""
    from rgsiam.build import build_model
    from rgsiam.config import Config
    from rgsiam.weights import load_shipped

    src = CompactCNN()
    torch.nn.init.constant_(src.features[0].weight, 0.25)
    path = tmp_path / "compact.pth"
    torch.save(src.state_dict(), path)
    for pretrained in (False, True):
        m = build_model(Config.preset("tiny", pretrained=pretrained, weights_path=str(path)))
        assert torch.equal(m.backbone.features[0].weight, src.features[0].weight), pretrained
    shipped = build_model(Config.preset("tiny", pretrained=True)).backbone.features[0].weight
    assert torch.equal(shipped, load_shipped("compact")["features.0.weight"])


def test_a_float64_network_stays_float64_and_passes_gradcheck():
    """The pose units undo bf16 autocast by casting to float32, but a float64 network is not cast down: the
    whole Siamese forward (backbone, GPRU, RPRU) runs in float64 and its input gradient passes gradcheck."""
    torch.manual_seed(0)
    m = SiameseNet("compact", hidden=16).double().eval()  # eval: BatchNorm statistics fixed, no dropout
    img, ref = torch.randn(2, 3, 32, 32, dtype=torch.float64), torch.randn(2, 3, 32, 32, dtype=torch.float64)
    out = m(img, ref)
    assert out.cur.x.dtype == out.q_rel.dtype == out.cur.feat.dtype == torch.float64

    def heads(a, b):
        o = m(a, b)
        return torch.cat((o.cur.x, o.cur.q, o.ref.x, o.x_rel, o.q_rel), 1)
    assert torch.autograd.gradcheck(heads, (img.requires_grad_(), ref.requires_grad_()), fast_mode=True)


def test_weights_path_takes_a_ddp_checkpoint_and_refuses_a_pickled_model(tmp_path):
    """A DDP-saved state dict (``module.`` prefixes, the classifier's ``module.fc.*`` still in it) loads: the
    prefix is stripped before the classifier is dropped. A whole pickled model is refused in one ValueError."""
    import torchvision

    src = torchvision.models.resnet18(weights=None)
    ddp = tmp_path / "r18_ddp.pth"
    torch.save({"state_dict": {"module." + k: v for k, v in src.state_dict().items()}}, ddp)
    assert "module.fc.weight" in torch.load(ddp, weights_only=True)["state_dict"]
    m = SiameseNet("resnet18", weights_path=ddp)
    assert torch.equal(m.backbone.layer4[1].conv2.weight, src.layer4[1].conv2.weight)
    whole = tmp_path / "r18_model.pth"
    torch.save(src, whole)
    with pytest.raises(ValueError, match="save model.state_dict"):
        SiameseNet("resnet18", weights_path=whole)
    garbage = tmp_path / "notes.pth"
    garbage.write_text("not weights")
    with pytest.raises(ValueError, match="not a file of weights"):
        SiameseNet("resnet18", weights_path=garbage)


def test_pretrained_offline_gives_clear_message(monkeypatch, tmp_path):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))  # empty cache: torchvision must try to download

    def no_network(*args, **kwargs):
        raise OSError("network unreachable")

    monkeypatch.setattr(torch.hub, "download_url_to_file", no_network)
    from rgsiam.weights import WeightsUnavailableError

    # its own class, so that the command line prints it as one line (tests/test_cli.py)
    with pytest.raises(WeightsUnavailableError, match=r"resnet18.*(Download|download).*weights_path"):
        SiameseNet("resnet18", pretrained=True)
    # the compact backbone's pretrained weights ship with the package: no network needed
    SiameseNet("compact", pretrained=True)


def test_bad_inputs():
    m = SiameseNet("compact")
    with pytest.raises(ValueError, match="backbone"):
        SiameseNet("vgg16")
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        m(torch.randn(2, 1, 32, 32))
    with pytest.raises(ValueError, match="same shape"):
        m(torch.randn(2, 3, 32, 32), torch.randn(3, 3, 32, 32))
    with pytest.raises(ValueError, match="img_ref"):
        m(torch.randn(2, 3, 32, 32), None, torch.randn(2, 3, 32, 32))
    with pytest.raises(TypeError, match="img must be a torch.Tensor"):
        m(torch.randn(2, 3, 32, 32).numpy())
    with pytest.raises(TypeError, match=r"img_ref has dtype torch.uint8: .*transforms"):
        m(torch.randn(2, 3, 32, 32), torch.zeros(2, 3, 32, 32, dtype=torch.uint8))


def test_signature_is_the_design_contract():
    """docs/design.md: SiameseNet(backbone, pretrained, hidden, dropout); weights_path only by keyword."""
    m = SiameseNet("compact", False, 64, 0.5)
    assert m.gpru.fc.out_features == 64 and m.rpru.drop.p == 0.5
    with pytest.raises(TypeError):
        SiameseNet("compact", False, 64, 0.5, "weights.pth")


def test_count_parameters_counts_trainable_and_shared_once():
    lin = nn.Linear(3, 2)  # 3 * 2 weights + 2 biases
    tied = nn.Sequential(lin, nn.ReLU(), lin, nn.Linear(2, 1))  # lin twice: counted once; + 2 + 1
    assert count_parameters(lin) == 8 and count_parameters(tied) == 11
    tied[3].weight.requires_grad_(False)
    assert count_parameters(tied) == 9


def _antisymmetric_rpru(m: SiameseNet, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Set the RPRU (hidden = 2D, no dropout) to x_rel = P d, q_rel = (1, P' d) with d = f_in[:D] - f_in[D:], so
    that its output tells which half of its input is which. Returns P (3, D) and P' (3, D)."""
    d = m.feat_dim
    assert m.rpru.fc.out_features == 2 * d
    g = torch.Generator().manual_seed(seed)
    P, Pq = torch.randn(3, d, generator=g), torch.randn(3, d, generator=g)
    eye = torch.eye(d)
    with torch.no_grad():
        m.rpru.fc.weight.copy_(torch.cat((torch.cat((eye, -eye), 1), torch.cat((-eye, eye), 1))))  # [relu(d), relu(-d)]
        m.rpru.fc.bias.zero_()
        m.rpru.fc_x.weight.copy_(torch.cat((P, -P), 1))  # P relu(d) - P relu(-d) = P d
        m.rpru.fc_x.bias.zero_()
        m.rpru.fc_q.weight.copy_(torch.cat((torch.zeros(1, 2 * d), torch.cat((Pq, -Pq), 1))))
        m.rpru.fc_q.bias.copy_(torch.tensor([1.0, 0.0, 0.0, 0.0]))
    return P, Pq


def test_rpru_input_order_is_current_then_reference():
    """The RPRU sees [f, f_ref] (current first), as eq. e:rel_pos / e:rel_ort define x_rel = x - x_ref and
    q_rel = conj(q_ref) * q: with an RPRU that is antisymmetric in its two halves, swapping the images negates
    x_rel and conjugates q_rel, just as swapping the poses does in geometry.relative_pose."""
    m = SiameseNet("compact", hidden=512, dropout=0.0).eval()
    P, Pq = _antisymmetric_rpru(m)
    img, ref = torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32)
    with torch.no_grad():
        fwd, bwd = m(img, ref), m(ref, img)
        diff = m(img).feat - m(ref).feat  # f - f_ref from single streams
    assert torch.allclose(fwd.x_rel, diff @ P.T, atol=1e-4)  # the sign says f comes first
    assert torch.allclose(fwd.q_rel[:, 1:], diff @ Pq.T, atol=1e-4)
    assert fwd.x_rel.abs().min() > 1e-3  # not a vacuous sign check
    assert torch.allclose(bwd.x_rel, -fwd.x_rel, atol=1e-4)
    assert torch.allclose(bwd.q_rel, qconj(fwd.q_rel), atol=1e-4)


def test_dropout_active_in_train_mode_only():
    """Dropout (p = 0.2, after the hidden layer of both units) draws a new mask on every training call and is off
    in eval mode; without dropout two training calls agree, so the difference comes from dropout alone."""
    img, ref = torch.randn(4, 3, 32, 32), torch.randn(4, 3, 32, 32)
    m = SiameseNet("compact", dropout=0.2)
    a, b = m(img, ref), m(img, ref)
    assert not torch.allclose(a.cur.x, b.cur.x) and not torch.allclose(a.x_rel, b.x_rel)
    assert torch.equal(a.cur.feat, b.cur.feat)  # the backbone has no dropout
    m.eval()
    with torch.no_grad():
        c, d = m(img, ref), m(img, ref)
    assert torch.equal(c.cur.x, d.cur.x) and torch.equal(c.q_rel, d.q_rel)
    # the share of hidden units zeroed in training is p, and survivors are scaled by 1 / (1 - p)
    seen = []
    m.train()
    m.gpru.drop.register_forward_hook(lambda mod, inp, out: seen.append((inp[0], out)))
    m(torch.randn(64, 3, 32, 32))
    h, out = seen[0]
    alive = h > 0
    zeroed = (out[alive] == 0).float().mean().item()
    assert 0.17 < zeroed < 0.23
    kept = out[alive] != 0
    assert torch.allclose(out[alive][kept], h[alive][kept] / 0.8)
    no_drop = SiameseNet("compact", dropout=0.0)
    e, f = no_drop(img, ref), no_drop(img, ref)
    assert torch.equal(e.cur.x, f.cur.x) and torch.equal(e.x_rel, f.x_rel)


def test_compact_pool_grid_keeps_layout_and_fits_shipped_weights():
    """pool=g averages the last map over g x g cells: the feature is the cells' means, concatenated (checked
    against means computed by hand), whose average is the global feature; the shipped weights load into every
    grid (pooling has no weights); a ResNet refuses a grid."""
    from rgsiam.model import CompactCNN

    torch.manual_seed(0)
    g1, g2 = CompactCNN(), CompactCNN(pool=2)
    g2.load_state_dict(g1.state_dict())
    g1.eval(), g2.eval()
    img = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        f1, f2 = g1(img), g2(img)
        fmap = g1.features(img)  # (2, 256, 4, 4)
    assert g2.out_dim == 1024 and f2.shape == (2, 1024) and f1.shape == (2, 256)
    cells = fmap.unfold(2, 2, 2).unfold(3, 2, 2).mean((-1, -2))  # (2, 256, 2, 2) by hand
    torch.testing.assert_close(f2, cells.flatten(1))
    torch.testing.assert_close(f2.view(2, 256, 4).mean(-1), f1)  # the 4 cells average to the global feature
    m = SiameseNet("compact", pretrained=True, pool=2)
    assert m.feat_dim == 1024 and m.gpru.fc.in_features == 1024 and m.rpru.fc.in_features == 2048
    assert m(torch.randn(2, 3, 64, 64)).feat.shape == (2, 1024)
    with pytest.raises(ValueError, match="compact"):
        SiameseNet("resnet18", pool=2)
    with pytest.raises(ValueError, match="pool"):
        CompactCNN(pool=0)
