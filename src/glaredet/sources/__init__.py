"""Data sources: every kind of labelled (or unlabelled) frames glaredet learns from or is
judged on, one reader each, listed by a dataset manifest.

- :mod:`~glaredet.sources.items`: frames, boxes, problems, a source's report;
- :mod:`~glaredet.sources.yolo`: boxes in YOLO format (``data.yaml``, ``images/``,
  ``labels/``) with a class map;
- :mod:`~glaredet.sources.folders`: glare-free frames, image + mask folder pairs, the
  paper's release;
- :mod:`~glaredet.sources.groups`: groups that must stay in one fold, and grouped folds;
- :mod:`~glaredet.sources.manifest`: the TOML manifest and ``glaredet data check``.
"""

from glaredet.sources.groups import group_frames, grouped_folds, original_name
from glaredet.sources.items import Box, Frame, Problem, SourceReport
from glaredet.sources.manifest import (
    SourceSpec,
    check_manifest,
    read_manifest,
    read_source,
    usable_source,
)

__all__ = [
    "Box",
    "Frame",
    "Problem",
    "SourceReport",
    "SourceSpec",
    "check_manifest",
    "group_frames",
    "grouped_folds",
    "original_name",
    "read_manifest",
    "read_source",
    "usable_source",
]
