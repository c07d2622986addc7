"""The demo's run (``python -m rgsiam demo``): which configuration it trains, and why each setting is there.

Every setting beyond the ``cpu`` preset was chosen on the indoor validation sequence, by the protocol
(:data:`DEMO_CHOSEN`) or by the rule of ``benchmarks/demo_levers.md`` (:data:`DEMO_LEVERS`), except the size the
scene is rendered at (:data:`DEMO_SCENE`, a cost choice); the test split chose nothing. ``rgsiam.cli`` runs it and
prints the table.
"""

from __future__ import annotations

from .config import Config

__all__ = ["DEMO_SCENE", "DEMO_CHOSEN", "DEMO_LEVERS", "DEMO_QUICK", "DEMO_BASE", "demo_config"]


# The demo renders the indoor "cpu" scene at 96x72 instead of 160x120: the network sees 64 px crops of a
# 72 px image anyway, and a fresh clone renders the scene once, at 0.36 of the pixels.
DEMO_SCENE = {"width": 96, "height": 72}


# The settings the protocol's stages A and B chose on the indoor validation sequence (results/protocol.md;
# results/selection.json; tests/test_cli.py checks that these are still its choice). The cpu preset keeps
# lr 1e-3, stage A's choice outdoors.
DEMO_CHOSEN = {"lr": 2e-3, "alpha": 100.0, "pretrained": True}

# What benchmarks/demo_levers.md's rule chose on validation for the demo (tests/test_demo_levers.py checks it
# against the committed runs): the first two blocks frozen and their output cached for 8 fixed crops per
# training image (so a step runs only the last two blocks and the pose units), ten more training sequences of
# the same room, and 50 epochs. The scene renders 16 sequences instead of 6; sequences 1-6 are the same frames
# as before (each sequence is drawn from the seed and its number alone), so the test split (3, 6) and the
# validation sequence (5, named here because the default would be the last training sequence, 16) are
# unchanged, and the demo trains on 1, 2, 4 and 7-16. Round 13 then raised its lr from DEMO_CHOSEN's 2e-3 to 4e-3,
# the quick demo's (below the lr 2e-3 runs on validation on each of 3 seeds).
DEMO_LEVERS = {"freeze_blocks": 2, "stem_crops": 8, "scene_params": {**DEMO_SCENE, "sequences": 16},
               "val_sequences": [5], "epochs": 50, "lr": 4e-3}

# ``demo --quick``: the levers with 8 sequences and 30 epochs, the shortest cached setting of rounds 7-9 of
# benchmarks/demo_levers.md, at the levers' lr 4e-3, which round 12's rule chose for it on validation, below the
# same setting at 2e-3 on each of 3 seeds (tests/test_demo_levers.py checks the choice against the committed
# records). A shorter demo at a known cost in accuracy against the default one; the numbers are in the README.
DEMO_QUICK = {**DEMO_LEVERS, "scene_params": {**DEMO_SCENE, "sequences": 8}, "epochs": 30}

# The demo before the levers: the cpu preset with DEMO_CHOSEN on the DEMO_SCENE rendering (a lever's
# ``scene_params`` replaces DEMO_SCENE whole).
DEMO_BASE = dict(DEMO_CHOSEN, scene_params=DEMO_SCENE)


def demo_config(preset: str = "cpu", quick: bool = False, **overrides) -> Config:
    """The demo's run: the full model (G+C+R+M, MDLoss, next pairs) on the synthetic indoor scene.

    ``cpu``: the preset's cosine run from the pretrained backbone, at the lr and alpha chosen on the
    validation split (:data:`DEMO_CHOSEN`), with the levers chosen on validation (:data:`DEMO_LEVERS`: the
    scene, its validation sequence, the frozen and cached first two blocks, the number of epochs, the lr); with
    ``quick``, :data:`DEMO_QUICK` instead (fewer sequences and epochs). The final model is reported; it is the
    one the cosine schedule leaves at lr 0, chosen by no split. ``tiny``: 4 epochs."""
    if quick and preset != "cpu":
        raise ValueError("--quick shortens the cpu demo; the tiny one takes seconds already")
    levers = DEMO_QUICK if quick else DEMO_LEVERS
    base = {"cpu": {**DEMO_BASE, **levers}, "tiny": dict(epochs=4, eval_every=2)}.get(preset, {})
    base.update(overrides)
    return Config.preset(preset, **base)
