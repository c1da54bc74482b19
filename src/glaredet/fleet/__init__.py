"""Glare over a fleet's files on Ray Data: ``glaredet fleet`` and ``glaredet fleet-summary``.

Needs the ``fleet`` extra (``pip install 'glaredet[fleet]'``: Ray Data, pyarrow, pandas).
The planning, decoding, detection and Parquet steps are plain modules
(:mod:`~glaredet.fleet.units`, :mod:`~glaredet.fleet.decode`,
:mod:`~glaredet.fleet.detect`, :mod:`~glaredet.fleet.parts`); only
:mod:`~glaredet.fleet.pipeline` imports Ray, when a job runs.
"""

from __future__ import annotations

from glaredet.fleet.pipeline import FleetSummary, detect_dataset

__all__ = ["FleetSummary", "detect_dataset"]
