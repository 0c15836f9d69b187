"""Benchmark metrics, matching the field's reference code.

Phase recognition (Cholec80 conventions), anticipation (Rivoir et al.),
triplet AP (ivtmetrics), segmentation (MS-TCN / ED-TCN), dataset complexity
and confidence calibration. All take numpy or JAX arrays with frames on
axis 0 and raise ``ValueError`` naming the argument on bad input.
"""

from jspartan.metrics.anticipation import anticipation_mae, anticipation_targets, horizon_frames
from jspartan.metrics.calibration import expected_calibration_error, reliability_bins
from jspartan.metrics.complexity import complexity
from jspartan.metrics.phase import phase_accuracy, phase_metrics
from jspartan.metrics.segmentation import (
    edit_score,
    f1_at_k,
    frame_accuracy,
    levenshtein,
    segmentation_scores,
    segments,
)
from jspartan.metrics.triplet import (
    COMPONENTS,
    arm_labels_to_triplets,
    arm_scores_to_triplets,
    average_precision,
    component_classes,
    full_mapping,
    triplet_map,
    triplet_summary,
)

__all__ = [
    "COMPONENTS",
    "anticipation_mae",
    "anticipation_targets",
    "arm_labels_to_triplets",
    "arm_scores_to_triplets",
    "average_precision",
    "complexity",
    "component_classes",
    "edit_score",
    "expected_calibration_error",
    "f1_at_k",
    "frame_accuracy",
    "full_mapping",
    "horizon_frames",
    "levenshtein",
    "phase_accuracy",
    "phase_metrics",
    "reliability_bins",
    "segmentation_scores",
    "segments",
    "triplet_map",
    "triplet_summary",
]
