"""Datasets: 7-Scenes and Cambridge Landmarks loaders, synthetic scenes in their layouts, image pairs, transforms.

See ``data/README.md`` for obtaining the real datasets and for how the synthetic scenes are made.
"""

from .cambridge import Cambridge
from .pairs import PairDataset
from .sevenscenes import SevenScenes
from .splits import SYNTHETIC_VALIDATION, SequenceSubset, default_validation, holdout_sequences
from .synthetic import SyntheticScene, default_root
from .transforms import IMAGENET_MEAN, IMAGENET_STD, paper_transforms, small_transforms

__all__ = ["SevenScenes", "Cambridge", "SyntheticScene", "PairDataset", "paper_transforms", "small_transforms",
           "IMAGENET_MEAN", "IMAGENET_STD", "default_root", "holdout_sequences", "default_validation",
           "SYNTHETIC_VALIDATION", "SequenceSubset"]
