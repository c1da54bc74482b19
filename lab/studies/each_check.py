"""What does each of the shipped frame checks add? (issue "Real cameras, part 2": "what
each hand-set check was measured to add")

``glaredet.decision`` keeps a region of the Otsu + floor mask only if it passes the
checks: some of its pixels washed out (white clipping), a surround that is not clipped
white too, and a frame share of at least the minimum area; the kept regions are then grown
to a lower probability (growth, which moves the mask and not ``has_glare``). This study
decides every frame under ``--model``'s own checks and with one check at a time taken out
(:data:`RULES`), then with all of them out, nothing fitted:

- the frames of ``--sources`` of a manifest (which the shipped models never trained on),
  by camera and, for the box source, by what its boxes hold (a sun, headlights only,
  nothing);
- with ``--release-folds``, the release out of fold: each image and each of its
  glare-free crops by the CV's fold model that never saw it, and each image's pixel F1
  paired with the model's own checks.

It is :mod:`lab.studies.white_channel` with other rules. Run: ``python -m
lab.studies.each_check --model default --release-folds
results/cv_models/default/rgb+photometric`` (about 3 minutes on 2 cores; writes
``results/study_each_check.json``); for ``fast``, its fold models from ``lab cv --keep``
and ``--out results/study_each_check_fast.json``.
"""

from __future__ import annotations

from collections.abc import Sequence

from lab.studies.white_channel import Rules, run_study

# (name, the fields changed) — every other field is the model's own
RULES: Rules = (
    ("own", {}),
    ("no white clipping", {"min_saturated": 0.0}),
    ("no surround", {"max_surround": 256}),
    ("minimum area 0.5%", {"min_area": 0.005}),
    ("no minimum area", {"min_area": 0.0}),
    ("no growth", {"grow_to": 1.0}),
    ("none", {"min_saturated": 0.0, "max_surround": 256, "min_area": 0.0, "grow_to": 1.0}),
)
REFERENCE = "own"


def main(argv: Sequence[str] | None = None) -> int:
    return run_study(argv, __doc__, RULES, REFERENCE, "study_each_check.json")


if __name__ == "__main__":
    raise SystemExit(main())
