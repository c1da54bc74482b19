"""lab.studies.student_checks: a student's checks fitted to its teacher's frame decisions,
judged by the labels on each camera left out."""

from __future__ import annotations

import numpy as np

from glaredet.decision import DecisionConfig
from glaredet.fitchecks import candidate_checks
from lab.studies.student_checks import FLOORS, judge, markdown, student_candidates


def test_candidates_start_with_the_students_own_and_try_every_floor():
    own = DecisionConfig(p_min=0.35, min_area=0.005, saturation_channel="max")
    got = student_candidates(own)
    per_floor = len(candidate_checks(own))
    assert got[0] == own and len(got) == 1 + per_floor * len(FLOORS)
    assert [d.p_min for d in got[1::per_floor]] == list(FLOORS)
    assert {d.min_area for d in got} == {0.005, 0.01, 0.02}


def _scene():
    # two cameras: "sun" (4 glare frames, 2 clear) and "free/rc" (4 clear frames). The
    # teacher flags sun's glare frames and one of rc's clear frames (its mistake), never
    # sun's clear ones. Student candidates: 0 (its own) flags every frame; 1 copies the
    # teacher exactly; 2 follows the labels (glare frames only).
    camera = np.array(["sun"] * 6 + ["free/rc"] * 4)
    source = np.array(["sun"] * 6 + ["free"] * 4)
    glare = np.array([True] * 4 + [False] * 6)
    teacher = glare.copy()
    teacher[6] = True
    flags = np.zeros((10, 3), bool)
    flags[:, 0] = True
    flags[:, 1] = teacher
    flags[:, 2] = glare
    return flags, teacher, glare, camera, source


def test_the_copy_follows_the_teacher_and_the_label_fit_follows_the_labels():
    doc = judge(*_scene())
    sun, rc = doc["cameras"]["sun"], doc["cameras"]["free/rc"]
    # every fit that sees both cameras prefers the exact copy of the teacher (column 1):
    # on the teacher's flags it agrees on every frame
    assert doc["columns"]["sun"]["copied_everywhere"] == 1
    # with sun left out, the others' teacher flags are one clear frame flagged and three
    # not: column 1 copies them exactly, so sun is decided as the teacher decides it
    assert doc["columns"]["sun"]["copied_elsewhere"] == 1
    assert sun["copied_elsewhere"] == sun["teacher"] == {
        "recall": 1.0, "false_alarms": 0.0, "accuracy": 1.0}  # fmt: skip
    # rc's own frames are all clear: its labels alone cannot be fitted on, so with sun
    # left out labels_elsewhere keeps the student's own decision (column 0)
    assert doc["columns"]["sun"]["labels_elsewhere"] == 0
    assert sun["own"] == {"recall": 1.0, "false_alarms": 1.0, "accuracy": 4 / 6}
    # with rc left out, the fit on sun's labels picks column 1 (the first of the two that
    # decide sun perfectly): on rc it copies the teacher's mistake
    assert doc["columns"]["free/rc"]["labels_elsewhere"] == 1
    assert rc["teacher"] == {"recall": None, "false_alarms": 0.25, "accuracy": 0.75}
    assert rc["own"]["false_alarms"] == 1.0
    # a source pools its cameras' frames, each decided by its camera's fit
    assert doc["sources"]["free"] == rc


def test_markdown_has_a_row_per_source_and_camera():
    flags, teacher, glare, camera, source = _scene()
    doc = judge(flags, teacher, glare, camera, source)
    table = markdown(doc)
    assert table.count("\n") == 2 + 2 + 2 - 1  # header, rule, 2 sources, 2 cameras
    assert "| free/rc | 75.0% | 0.0% |" in table
