"""Exercise checks of notebook 04, siamese network (``notebooks/04_siamese_network.ipynb``)."""

from __future__ import annotations

from typing import Any, Optional

from .core import register
from .helpers import _number


@register("04.1", "04_siamese_network", "value",
          "The number of parameters of a ResNet18 model's RPRU with a hidden layer of 512 (D = 512), counted by hand.")
def _check_04_1(answer: Any) -> Optional[str]:
    from rgsiam.model import PoseRegressionUnit, count_parameters

    ref = count_parameters(PoseRegressionUnit(2 * 512, hidden=512))
    a = _number(answer)
    if a == ref:
        return None
    if a == count_parameters(PoseRegressionUnit(512, hidden=512)):
        return "the RPRU sees the concatenation [f, f_ref]: 2D = 1024 inputs, not D"
    if a == 2 * 512 * 512 + 512 * 3 + 512 * 4:
        return "the biases are missing (each FC layer has one per output)"
    if a == count_parameters(PoseRegressionUnit(2 * 512)):
        return "that is the RPRU with the paper's hidden layer of 1024 (the table's); here the hidden layer has 512"
    return "count each fully connected layer of the RPRU (its inputs, the hidden layer, its two outputs): weights plus biases"


@register("04.2", "04_siamese_network", "value",
          "Parameters of the ResNet50 model if the twins did not share weights (two backbones, two GPRUs, one RPRU).")
def _check_04_2(answer: Any) -> Optional[str]:
    from rgsiam.model import SiameseNet, count_parameters

    m = SiameseNet("resnet50")
    shared = count_parameters(m)
    ref = shared + count_parameters(m.backbone) + count_parameters(m.gpru)
    a = _number(answer)
    if a == ref:
        return None
    if a == shared:
        return "that is the shared model: without sharing, the backbone and the GPRU exist twice"
    if a == 2 * shared:
        return "the RPRU would still exist once: only the backbone and the GPRU are duplicated"
    if a == shared + count_parameters(m.backbone):
        return "the GPRU runs on each stream too: it would be duplicated as well"
    if abs(a - ref) <= 0.02 * ref:
        return ("close, but the check wants the exact count, a whole number: add up count_parameters of the parts "
                "instead of rounding the table's millions")
    return "list which parts each stream would own and which would stay single, then add up the table's counts"


@register("04.3", "04_siamese_network", "value",
          "With a triplet model(img, img_ref, img_neg) and B = 5, the batch size the backbone sees.")
def _check_04_3(answer: Any) -> Optional[str]:
    import torch

    from rgsiam.model import SiameseNet

    m = SiameseNet("compact").eval()
    seen = []
    h = m.backbone.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].shape[0]))
    img = torch.zeros(5, 3, 32, 32)  # B = 5
    with torch.no_grad():
        m(img, img, img)
    h.remove()
    ref = sum(seen)
    a = _number(answer)
    if a == ref:
        return None
    if a == 5:
        return "B = 5 is each stream's batch; the streams go through the backbone together"
    if a == 10:
        return "a triplet has three streams, not two"
    return "one backbone call on the three streams' images concatenated"
