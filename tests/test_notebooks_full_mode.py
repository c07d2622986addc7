"""The notebooks' ``TINY = False`` on the synthetic scenes trains the ``cpu`` preset for its own length.

Their text quotes the tiny runs, so the asserts on those numbers run only when ``TINY`` is set; these tests read
the parameter cell of each training notebook with ``TINY = False`` (nothing is trained or rendered) and check
that the run it would start is the ``cpu`` preset's, not 300 epochs of it.
"""

import json
from pathlib import Path

import pytest

from rgsiam.config import Config

ROOT = Path(__file__).resolve().parents[1]
TRAINING = ["03_global_loss", "05_relative_pose_loss", "06_relative_regression_loss", "07_metric_distance_loss",
            "08_full_training"]


class _Stop(Exception):
    pass


def _parameter_namespace(name: str, tiny: bool) -> dict:
    """The namespace after the notebook's import cell and its ``TINY = ...`` cell, with ``TINY`` set to ``tiny``
    and the loaders stubbed out (the parameter cell of 08 builds the datasets right after the config)."""
    cells = [c for c in json.loads((ROOT / "notebooks" / f"{name}.ipynb").read_text())["cells"]
             if c["cell_type"] == "code"]
    imports = "".join(cells[0]["source"]).replace("%matplotlib inline", "")
    params = next("".join(c["source"]) for c in cells if "".join(c["source"]).startswith("TINY = True\n"))
    ns: dict = {}
    exec(compile(imports, f"{name} imports", "exec"), ns)

    def stop(*a, **k):
        raise _Stop

    ns["build_datasets"] = stop
    try:
        exec(compile(params.replace("TINY = True\n", f"TINY = {tiny}\n", 1), f"{name} parameters", "exec"), ns)
    except _Stop:
        pass
    return ns


@pytest.mark.parametrize("name", TRAINING)
def test_full_mode_on_synthetic_trains_the_cpu_preset_for_its_own_epochs(name):
    cpu = Config.preset("cpu")
    cfg = _parameter_namespace(name, tiny=False)["cfg"]
    assert cfg.preset == "cpu" and cfg.scene_size == "cpu" and cfg.backbone == cpu.backbone
    assert cfg.epochs == cpu.epochs, (name, cfg.epochs)


@pytest.mark.parametrize("name", TRAINING)
def test_tiny_mode_trains_the_tiny_scene(name):
    cfg = _parameter_namespace(name, tiny=True)["cfg"]
    assert cfg.preset == "tiny" and cfg.scene_size == "tiny" and cfg.epochs <= 20
