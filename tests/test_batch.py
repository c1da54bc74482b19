"""Folder runs: the worker pool keeps input order, reports bad files, finishes good ones."""

from __future__ import annotations

import io
import json

import pytest
import torch

from glaredet import GlareDetector
from glaredet.batch import plan_jobs, run_jobs
from glaredet.decision import DecisionConfig
from glaredet.io import read_image, write_image
from glaredet.model import ModelConfig, build_model
from glaredet.modelio import save_model
from glaredet.synthetic import example_scene


@pytest.fixture(scope="module")
def detector(tmp_path_factory):
    torch.manual_seed(0)
    net = build_model(ModelConfig(("rgb",), width=2, depth=2, input_size=32))
    d = save_model(tmp_path_factory.mktemp("m") / "m", net, DecisionConfig(p_min=0.0))
    return GlareDetector.load(d, backend="torch")


@pytest.fixture()
def folder(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    for i in range(7):
        write_image(src / f"im{i}.png", example_scene(40 + i, 30, seed=i)[0])
    (src / "im3b.png").write_bytes(b"not a png")  # corrupt, in the middle
    (src / "im9.jpg").write_bytes(b"")  # empty, at the end
    return src


@pytest.mark.parametrize("workers", [0, 1, 3])
def test_workers_keep_order_and_report_bad_files(detector, folder, tmp_path, workers):
    out = tmp_path / f"out{workers}"
    jobs = plan_jobs([str(folder), str(tmp_path / "missing.png")], out, with_overlay=True)
    buf = io.StringIO()
    ok, failed = run_jobs(jobs, detector, buf, workers=workers)
    recs = [json.loads(line) for line in buf.getvalue().splitlines()]
    assert [r["path"] for r in recs] == [str(j.path) for j in jobs]
    assert (ok, failed) == (7, 3)
    bad = {r["path"].rsplit("/", 1)[-1] for r in recs if "error" in r}
    assert bad == {"im3b.png", "im9.jpg", "missing.png"}
    for i in range(7):
        m = read_image(out / f"im{i}_mask.png")
        assert m.shape == (30, 40 + i, 3)
        assert (out / f"im{i}_overlay.jpg").is_file()
    assert not any(p.name.startswith("im3b") for p in out.iterdir())


def test_worker_pool_gives_what_a_single_thread_gives(detector, folder, tmp_path):
    outs = {}
    for w in (0, 2):
        jobs = plan_jobs([str(folder)], tmp_path / f"o{w}", with_overlay=False)
        buf = io.StringIO()
        run_jobs(jobs, detector, buf, workers=w)
        outs[w] = buf.getvalue().replace(f"o{w}", "o")
        masks = [read_image(j.mask_out) for j in jobs if j.mask_out.exists()]
        outs[f"m{w}"] = b"".join(m.tobytes() for m in masks)
    assert outs[0] == outs[2] and outs["m0"] == outs["m2"]
