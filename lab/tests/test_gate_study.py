"""lab.studies.gate: a model scored with its own checks and with another model's."""

from __future__ import annotations

import json
from dataclasses import replace

from PIL import Image

from glaredet.detector import GlareDetector, pretrained_dir
from glaredet.synthetic import glare_free_scene
from lab.studies import gate


def test_the_lent_checks_keep_the_models_floor_and_set_its_score_aside():
    own = GlareDetector.load(pretrained_dir("fast")).decision
    lent = replace(
        GlareDetector.load(pretrained_dir("default")).decision, p_min=0.95, max_surround=123
    )
    got = gate.gated(own, lent)
    assert got.p_min == own.p_min and got.max_surround == 123
    assert got.frame_score is None and not got.score_checks
    assert replace(got, p_min=lent.p_min) == replace(lent, frame_score=None, score_checks=False)


def test_the_study_scores_each_model_on_its_source_both_ways(tmp_path):
    free = tmp_path / "free"
    free.mkdir()
    for i, kind in enumerate(("overcast", "snow")):
        Image.fromarray(glare_free_scene(kind, 96, 64, seed=i)).save(free / f"{kind}.png")
    manifest = tmp_path / "m.toml"
    manifest.write_text('[[source]]\nname = "free"\nkind = "frames"\npath = "free"\n')
    out = tmp_path / "g.json"
    args = ["--manifest", str(manifest), "--gate-from", "default", "--out", str(out)]
    assert gate.main([*args, "--model", "fast", "--source", "free"]) == 0
    row = json.loads(out.read_text())["rows"][0]
    for key in ("own_checks", "checks_of_default"):
        assert row[key]["frames"] == 2 and 0.0 <= row[key]["false_alarms"] <= 1.0


def test_one_field_of_the_lent_checks_can_be_changed():
    import pytest

    lent = GlareDetector.load(pretrained_dir("default")).decision
    got = gate.with_changes(lent, ["max_surround=256", "saturation_channel=max", "grow_to=1"])
    assert (got.max_surround, got.saturation_channel, got.grow_to) == (256, "max", 1.0)
    assert replace(got, max_surround=lent.max_surround, saturation_channel=lent.saturation_channel,
                   grow_to=lent.grow_to) == lent  # fmt: skip
    with pytest.raises(SystemExit, match="expected FIELD=VALUE"):
        gate.with_changes(lent, ["nonsense=1"])
