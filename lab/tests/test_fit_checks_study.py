"""lab.studies.fit_checks: checks fitted on half of each camera's groups, judged on the rest."""

from __future__ import annotations

import numpy as np

from lab.studies.fit_checks import camera_of, judged, left_out


def test_camera_of_splits_a_frames_source_by_folder():
    assert camera_of("glare-free", "donkeycar/d_1", "frames") == "glare-free/donkeycar"
    assert camera_of("glare-free", "d_1", "frames") == "glare-free"
    assert camera_of("headlights-sun", "train/x", "boxes") == "headlights-sun"


def test_each_camera_is_judged_on_the_half_it_was_not_fitted_on():
    # camera "sun": 4 groups of 2 glare frames and 1 clear one; camera "free/cam": 4 groups
    # of 2 clear frames. Candidate 0 (the model's own) flags nothing; 1 flags the glare and
    # free/cam's clear frames; 2 flags the glare and sun's clear frames.
    camera = np.array(["sun"] * 12 + ["free/cam"] * 8)
    glare = np.array([True, True, False] * 4 + [False] * 8)
    groups = np.array([f"g{i // 3}" for i in range(12)] + [f"f{i // 2}" for i in range(8)])
    flags = np.zeros((20, 3), bool)
    flags[:12][glare[:12], 1:] = True
    flags[12:, 1] = True
    flags[:12][~glare[:12], 2] = True
    doc = judged(flags, glare, camera, groups, repeats=3)
    assert doc["fitted_columns"] == {2: 6}  # 3 halvings, both ways
    sun, free = doc["cameras"]["sun"], doc["cameras"]["free/cam"]
    assert sun["own"] == {"recall": 0.0, "false_alarms": 0.0, "accuracy": round(2 / 6, 4)}
    # pooled, a half of sun's 2 clear frames cost less than free/cam's 4: candidate 2
    assert sun["fitted"] == {"recall": 1.0, "false_alarms": 1.0, "accuracy": round(4 / 6, 4)}
    assert free["fitted"] == {"recall": None, "false_alarms": 0.0, "accuracy": 1.0}
    # fitted on its own half, the sun camera keeps its clear frames: candidate 1
    assert sun["fitted_here"] == {"recall": 1.0, "false_alarms": 0.0, "accuracy": 1.0}
    assert free["fitted_here"] == free["fitted"]


def test_a_left_out_camera_is_judged_by_the_checks_fitted_on_the_others():
    # "sun" holds glare and clear frames, "a" and "b" clear frames only. Candidate 1 flags
    # sun's glare and camera b's frames; candidate 2 flags sun's glare and camera a's.
    camera = np.array(["sun"] * 4 + ["a"] * 4 + ["b"] * 4)
    glare = np.array([True, True, False, False] + [False] * 8)
    flags = np.zeros((12, 3), bool)
    flags[:2, 1:] = True
    flags[8:, 1] = True
    flags[4:8, 2] = True
    out = left_out(flags, glare, camera)
    assert set(out) == {"a", "b"}  # without sun, nothing with glare to fit on
    # fitted without a, the checks that flag only a look perfect: a camera's quirk is unseen
    assert out["a"]["column"] == 2 and out["a"]["fitted_elsewhere"]["false_alarms"] == 1.0
    assert out["b"]["column"] == 1 and out["b"]["fitted_elsewhere"]["false_alarms"] == 1.0
    assert out["a"]["own"] == {"recall": None, "false_alarms": 0.0, "accuracy": 1.0}


def test_the_release_joins_as_two_cameras_of_glare_and_clear_crops():
    from glaredet.fitchecks import FrameTable
    from lab.studies.fit_checks import with_release

    table = FrameTable(
        np.zeros((2, 3), bool), np.array([True, False]), [("s", "a"), ("s", "b")], []
    )
    out = with_release(table, np.ones((3, 3), bool), np.zeros((1, 3), bool))
    assert out.flags.shape == (6, 3) and out.glare.tolist() == [
        True,
        False,
        True,
        True,
        True,
        False,
    ]
    assert [s for s, _ in out.ids] == ["s", "s", "release", "release", "release", "release crops"]
