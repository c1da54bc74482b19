"""lab.studies.veiling: the same veils for every model, rates in range, one JSON."""

from __future__ import annotations

import json

from PIL import Image

from glaredet.synthetic import glare_free_scene
from lab.studies import veiling


def _frames(tmp_path):
    free = tmp_path / "free"
    free.mkdir()
    for i, kind in enumerate(("overcast", "clouds", "snow")):
        Image.fromarray(glare_free_scene(kind, 96, 64, seed=i)).save(free / f"{kind}.png")
    manifest = tmp_path / "m.toml"
    manifest.write_text('[[source]]\nname = "free"\nkind = "frames"\npath = "free"\n')
    return manifest


def test_the_study_scores_clear_and_veiled_frames_with_the_same_veils(tmp_path):
    manifest = _frames(tmp_path)
    out = tmp_path / "v.json"
    res = veiling.main(
        ["--model", "fast", "--data", str(manifest), "--source", "free", "--out", str(out)]
    )
    row = res["models"]["fast"]
    assert row["frames"] == 3
    for key in ("clear_flagged", "veiled_found", "veil_pixels_covered"):
        assert 0.0 <= row[key] <= 1.0
    assert json.loads(out.read_text()) == res
    again = veiling.score(veiling.load("fast"), veiling.source_frames(manifest, ["free"]), 0)
    assert again == row  # seeded by the frame's index: every model sees the same veils


def test_a_missing_source_is_named(tmp_path):
    import pytest

    with pytest.raises(SystemExit, match="no source named 'nope'"):
        veiling.source_frames(_frames(tmp_path), ["free", "nope"])
