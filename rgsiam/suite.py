"""The ablation suite of the paper (sec. Discussion): which configurations each table compares.

:data:`TABLES` maps a table key to its title, the paper's label stem and its columns; a :class:`Run` is one
training configuration (loss terms, metric loss, reference selection), the rest comes from the preset. A
configuration shared by several tables (G, G+C, G+C+R, the full loss) is one job per seed and scene.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from .config import Config

__all__ = ["Run", "FULL", "GCR", "TABLES", "SCENES", "PAPER_SCENES", "paper_label", "suite_runs", "run_id",
           "job_config"]


@dataclass(frozen=True)
class Run:
    """One training configuration of the ablations (the rest comes from the preset)."""

    terms: str
    metric: str = "md"
    pairs: str = "next"

    @property
    def key(self) -> str:
        """``terms|metric|pairs``, the metric ``-`` without M: two columns with one key train the same run."""
        m = self.metric if "M" in self.terms.split("+") else "-"
        return f"{self.terms}|{m}|{self.pairs}"

    @property
    def slug(self) -> str:
        """Folder-friendly name: ``GCRM-md-next``, ``GC-next``."""
        m = f"-{self.metric}" if "M" in self.terms.split("+") else ""
        return f"{self.terms.replace('+', '')}{m}-{self.pairs}"


FULL = Run("G+C+R+M")
GCR = Run("G+C+R")

# table key -> (title, paper label stem, [(our column, run, paper column for indoor, paper column for outdoor)])
TABLES: dict[str, tuple] = {
    "loss": ("Loss analysis", "tab:loss analysis", [
        ("G", Run("G"), "G", "G"), ("G+C", Run("G+C"), "G+C", "G+C"), ("G+C+R", GCR, "G+C+R", "G+C+R"),
        ("G+C+R+M", FULL, "Ours", "Ours")]),
    "rel_loss": ("Comparison of relative geometry losses", "tab:rel_loss analysis", [
        ("G", Run("G"), "G", "G"), ("G+M", Run("G+M"), "G+M", "G+M"), ("G+C", Run("G+C"), "G+C", "G+C"),
        ("G+R", Run("G+R"), "G+R", "G+R"), ("G+C+R+M", FULL, "Ours", "Ours")]),
    "metric": ("Comparison of metric losses", "tab:metric_loss analysis", [
        ("G+C+R+Siamese", Run("G+C+R+M", metric="siamese"), "LossSiamese", "LossSiamese"),
        ("G+C+R+Triplet", Run("G+C+R+M", metric="triplet"), "LossTriplet", "LossTriplet"),
        ("G+C+R+MDLoss", FULL, "Ours", "Ours")]),
    "reference": ("Reference image selection", "tab:refence performance", [
        ("G+C+R", GCR, "G+R+C", "G+C+R"), ("Random", Run("G+C+R+M", pairs="random"), "Random", "Random"),
        ("Next", FULL, "Next", "Next")]),
    "similarity": ("Paired-image similarity", "tab:dataset_details", []),
}
# our synthetic scene -> (label, paper table suffix per table stem, paper dataset name)
SCENES = {"indoor": ("synthetic indoor (7-Scenes layout)", "7Scene", "7-Scenes"),
          "outdoor": ("synthetic outdoor (Cambridge layout)", "Cam", "Cambridge")}
PAPER_SCENES = {"indoor": ("Chess", "Fire", "Heads", "Office", "Pumpkin", "Red Kitchen", "Stairs"),
                 "outdoor": ("KingsCollege", "OldHospital", "ShopFacade", "StMarysChurch")}


def paper_label(stem: str, kind: str) -> str:
    """The paper's LaTeX label of table ``stem`` for the scene ``kind`` (e.g. ``tab:loss analysis:7Scene``)."""
    suffix = SCENES[kind][1]
    if stem == "tab:refence performance" and kind == "indoor":
        suffix = "7scene"  # the paper's own spelling of this label
    return f"{stem}:{suffix}"


def suite_runs(tables: Sequence[str], scenes: Sequence[str], seeds: int) -> list[tuple[str, Run, int]]:
    """The unique (scene, run, seed) jobs the chosen tables need, in a stable order (shared columns once)."""
    unknown = [t for t in tables if t not in TABLES]
    if unknown:
        raise ValueError(f"unknown table(s) {unknown}; choose from {list(TABLES)}")
    runs = list(dict.fromkeys(r for t in tables for _, r, _, _ in TABLES[t][2]))
    return [(kind, r, s) for s in range(seeds) for kind in scenes for r in runs]


def run_id(kind: str, run: Run, seed: int) -> str:
    """The run's folder under the suite's: ``<kind>/<slug>/seed<N>``."""
    return f"{kind}/{run.slug}/seed{seed}"


def job_config(preset: str, kind: str, run: Run, seed: int, root=None, overrides: dict | None = None) -> Config:
    """The Config of one suite job: ``preset`` on the synthetic scene ``kind`` with the run's terms, metric,
    pairs and ``seed``, plus ``overrides``, which must not name those (the command line refuses them)."""
    over = dict(overrides or {})
    if root is not None:
        over["root"] = str(root)
    return Config.preset(preset, data="synthetic", scene=kind, terms=run.terms, metric=run.metric,
                         pairs=run.pairs, seed=seed, **over)
