"""Fuzz targets (hypothesis): any bytes as an image file, any JSON as a model config.

The contract: ``read_image`` returns ``(H, W, 3) uint8`` or raises ``ImageReadError``,
and ``detect`` on what it returns gives a result; ``parse_config`` returns a model's
files or raises ``ModelFileError``. Nothing else, ever. ``make test`` runs a bounded
number of examples (about 20 seconds); ``make fuzz`` runs many more
(``GLAREDET_FUZZ_EXAMPLES``) and then the same contracts under atheris, coverage-guided
(``fuzz/atheris_targets.py``). A crasher found becomes a regression test below.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from glaredet.errors import ImageReadError, ModelFileError
from glaredet.io import read_image
from glaredet.modelio import parse_config

EXAMPLES = int(os.environ.get("GLAREDET_FUZZ_EXAMPLES", "150"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def _seed_files() -> list[bytes]:
    """Small valid files of the formats read_image takes, to mutate."""
    rng = np.random.default_rng(0)
    out = []
    for fmt, mode in (("PNG", "RGB"), ("JPEG", "RGB"), ("PNG", "RGBA"), ("GIF", "P"),
                      ("BMP", "RGB"), ("TIFF", "I;16"), ("WEBP", "RGB"), ("PNG", "L")):  # fmt: skip
        buf = io.BytesIO()
        a = rng.integers(0, 255, (9, 13, 3), dtype=np.uint8)
        if mode == "I;16":
            im = Image.fromarray(a[..., 0].astype(np.uint16) * 257)
        else:
            im = Image.fromarray(a).convert(mode)
        im.save(buf, fmt)
        out.append(buf.getvalue())
    return out


SEEDS = _seed_files()


@st.composite
def mutated_files(draw: st.DrawFn) -> bytes:
    data = bytearray(draw(st.sampled_from(SEEDS)))
    for _ in range(draw(st.integers(0, 8))):
        kind = draw(st.sampled_from(["flip", "cut", "insert", "truncate"]))
        at = draw(st.integers(0, max(0, len(data) - 1)))
        if kind == "flip" and data:
            data[at] = draw(st.integers(0, 255))
        elif kind == "cut":
            del data[at : at + draw(st.integers(1, 16))]
        elif kind == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=16))
        else:
            data = data[:at]
    return bytes(data)


def tiny_detector(folder: Path) -> object:
    """A detector of a small random network (saved under ``folder``), on torch."""
    import torch

    from glaredet import GlareDetector
    from glaredet.decision import DecisionConfig
    from glaredet.model import ModelConfig, build_model
    from glaredet.modelio import save_model

    torch.manual_seed(0)
    net = build_model(ModelConfig(("rgb", "photometric"), width=2, depth=2, input_size=32))
    d = save_model(folder / "m", net, DecisionConfig(p_min=0.0))
    return GlareDetector.load(d, backend="torch")


@pytest.fixture(scope="module")
def detector(tmp_path_factory):
    return tiny_detector(tmp_path_factory.mktemp("m"))


@FUZZ
@given(data=st.one_of(mutated_files(), st.binary(max_size=64)))
def test_any_bytes_are_an_image_or_one_clear_error(data, detector, tmp_path):
    image_contract(data, detector, tmp_path / "input.png")


def image_contract(data: bytes, detector: object, path: Path) -> None:
    """``data`` as a file: an ``(H, W, 3) uint8`` image that ``detector`` detects on, or one
    line of ``ImageReadError`` naming the file (the atheris target runs this too)."""
    path.write_bytes(data)
    try:
        image = read_image(path, max_pixels=4_000_000)
    except ImageReadError as exc:
        assert str(path) in str(exc) and "\n" not in str(exc)
        return
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    r = detector.detect(image)  # type: ignore[attr-defined]
    assert r.mask.shape == image.shape[:2] and r.has_glare in (True, False)


def _config_doc() -> dict:
    return {
        "format": "glaredet-model",
        "version": 1,
        "model": {"representations": ["rgb"], "width": 2, "depth": 2, "input_size": 32},
        "decision": {"p_min": 0.5},
        "training": {},
    }


SCALARS = st.none() | st.booleans() | st.integers(-(2**40), 2**40) | st.floats()
JSON = st.recursive(
    SCALARS | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)
KEYS = ["representations", "width", "depth", "input_size", "window", "separable", "context",
        "encoder", "members", "p_min", "method", "min_area", "saturation_level",
        "saturation_channel", "max_surround", "white_level", "grow_to", "frame_score"]  # fmt: skip


@FUZZ
@given(
    section=st.sampled_from(["model", "decision", None]),
    key=st.sampled_from(KEYS),
    value=JSON,
)
def test_any_json_is_a_model_config_or_one_clear_error(section, key, value):
    doc: object = _config_doc()
    if section is None:
        doc = value  # the whole document replaced
    else:
        doc[section][key] = value  # type: ignore[index]
    config_contract(json.loads(json.dumps(doc)))


def config_contract(doc: object) -> None:
    """Any parsed JSON: a model's files, within bounds, or one line of ``ModelFileError``
    (the atheris target runs this too)."""
    try:
        files = parse_config(doc, "config.json", Path("."))
    except ModelFileError as exc:
        assert "\n" not in str(exc)
        return
    assert files.model.input_size <= 2048 and files.model.width >= 1


# ------------------------------------------------------------------ crashers found
def test_a_config_whose_model_is_a_list_is_refused():
    doc = _config_doc()
    doc["model"] = ["rgb"]
    with pytest.raises(ModelFileError, match="must be JSON objects"):
        parse_config(doc, "config.json", Path("."))


def test_a_representation_that_is_not_a_name_is_refused():
    doc = _config_doc()
    doc["model"]["representations"] = [None]
    with pytest.raises(ModelFileError, match="representations must be a list of names"):
        parse_config(doc, "config.json", Path("."))
