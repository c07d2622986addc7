"""Exercise checks for the course notebooks.

Each exercise has an id like ``"05.2"`` (notebook 05, exercise 2), a kind (``"value"``, ``"choice"`` or
``"implement"``), a one-line statement and a checker. A notebook's exercise cell holds the student's answer, blank
at first (``None``, ``...`` or a function whose body is ``...``), and ends with ``check("05.2", answer)``, which
prints exactly one line: ``not answered yet``, ``correct`` or a hint aimed at the likely mistake. Every notebook
imports ``check`` in its first code cell, so any exercise cell runs on its own after that one.

Checkers never look at the notebook's own variables: each computes its reference from ``rgsiam`` on fixed inputs
(seeded random batches, edge cases such as antipodal quaternions), so a wrong notebook cannot agree with itself.
Implement checks compare the student's function with the module's on those inputs, in float64, and run
``torch.autograd.gradcheck`` where gradients matter.

Layout: ``core.py`` holds the registry and ``check``; ``helpers.py`` the answer parsing and fixed inputs the checkers
share; ``nb_01_pose_representation.py`` ... ``nb_10_image_similarity.py`` one notebook's checks each, registered
when this package is imported.
"""

from __future__ import annotations

from .core import EXERCISES, AnswerFormatError, Exercise, check, is_blank, register

# importing a notebook's module registers its exercises
from . import (  # noqa: F401
    nb_01_pose_representation,
    nb_02_datasets_and_pairs,
    nb_03_global_loss,
    nb_04_siamese_network,
    nb_05_relative_pose_loss,
    nb_06_relative_regression_loss,
    nb_07_metric_distance_loss,
    nb_08_full_training,
    nb_09_ablations,
    nb_10_image_similarity,
)

__all__ = ["Exercise", "EXERCISES", "AnswerFormatError", "register", "check", "is_blank"]
