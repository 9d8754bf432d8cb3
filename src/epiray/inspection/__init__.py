"""Automated multiple-view inspection: potential flaws, tracking, 3-D verification, evaluation.

Main entry points: :func:`inspect_sequence` (images + poses + model + casting volume),
:func:`inspect_series` (a GDXray-layout folder), :class:`InspectionParameters` (every global
parameter, documented), :func:`evaluate_boxes` / :func:`evaluate_flaws`.
"""

from .evaluation import BoxScores, FlawScores, box_matches, evaluate_boxes, evaluate_flaws
from .flaws import Flaw
from .parameters import C0001_VOLUME, InspectionParameters
from .pipeline import InspectionResult, inspect_sequence
from .series import inspect_series

__all__ = [
    "C0001_VOLUME", "BoxScores", "Flaw", "FlawScores", "InspectionParameters",
    "InspectionResult", "box_matches", "evaluate_boxes", "evaluate_flaws", "inspect_sequence",
    "inspect_series",
]
