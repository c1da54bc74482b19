"""Training from a manifest: masks, boxes and glare-free frames together (the box term,
the left-out surround of a box, clear frames), on hand-made tensors and tiny sources."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file

from glaredet.cli import main
from glaredet.errors import DatasetError, GlareDetError
from glaredet.losses import box_peak_loss, weighted_bce
from glaredet.sources import Box, read_manifest, read_source
from glaredet.training import RECIPES, TrainConfig, train
from glaredet.training.augment import augmenter, make_batch
from glaredet.training.frames import box_maps, prepare_sources, training_reports
from tests.helpers import mixed_sources, train_stopped_after_first_epoch


def _tiny(epochs: int):
    model, tc = RECIPES["tiny"]
    return model, replace(tc, epochs=epochs, threads=1)


# ------------------------------------------------------------------ the losses
def test_a_box_whose_inside_peaks_costs_less():
    """Half the box at logit 4 meets share 0.5 (loss softplus(-4)); a box at 0 costs log 2;
    only the top share counts, so the other half of the box may stay low."""
    ids = torch.zeros(1, 8, 8, dtype=torch.int64)
    ids[0, 2:6, 2:6] = 1  # 16 pixels
    low = torch.zeros(1, 1, 8, 8)
    peak = low.clone()
    peak[0, 0, 2:4, 2:6] = 4.0  # the upper half of the box
    got_low = float(box_peak_loss(low, ids, 0.5))
    got_peak = float(box_peak_loss(peak, ids, 0.5))
    assert got_low == pytest.approx(np.log(2.0), abs=1e-6)
    assert got_peak == pytest.approx(np.log1p(np.exp(-4.0)), abs=1e-6)
    # the whole box at share 1: the mean of 8 pixels at 4 and 8 at 0
    assert float(box_peak_loss(peak, ids, 1.0)) == pytest.approx(np.log1p(np.exp(-2.0)), 1e-6)


def test_the_box_term_is_the_mean_over_boxes_and_skips_cut_boxes():
    ids = torch.zeros(2, 8, 8, dtype=torch.int64)
    ids[0, :4, :4] = 1
    ids[0, 4:, 4:] = 2
    ids[1, 0, 0] = 1  # one pixel left of a box the crop cut: no term
    logits = torch.zeros(2, 1, 8, 8)
    logits[0, 0, :4, :4] = 10.0
    want = (np.log1p(np.exp(-10.0)) + np.log(2.0)) / 2
    assert float(box_peak_loss(logits, ids, 0.5)) == pytest.approx(want, abs=1e-6)
    none = torch.zeros(1, 8, 8, dtype=torch.int64)
    x = torch.zeros(1, 1, 8, 8, requires_grad=True)
    value = box_peak_loss(x, none, 0.5)
    value.backward()
    assert float(value.detach()) == 0.0
    assert x.grad is not None and float(x.grad.abs().sum()) == 0.0


def test_the_surround_of_a_box_gets_no_gradient_and_clear_frames_none_once_low():
    target = torch.zeros(1, 1, 6, 6)
    known = torch.ones(1, 1, 6, 6)
    known[0, 0, :3] = 0.0
    x = torch.zeros(1, 1, 6, 6, requires_grad=True)
    weighted_bce(x, target, 3.0, known=known).backward()
    assert x.grad is not None
    assert float(x.grad[0, 0, :3].abs().max()) == 0.0 and float(x.grad[0, 0, 3:].min()) > 0
    low = torch.full((1, 1, 6, 6), -30.0, requires_grad=True)  # a clear frame, all low
    weighted_bce(low, target, 3.0).backward()
    assert low.grad is not None and float(low.grad.abs().max()) < 1e-12


# ------------------------------------------------------------------ the frames
def test_box_maps_number_the_boxes_and_grow_their_surround():
    big = Box("sun", 0.5, 0.5, 0.5, 0.5)  # x, y 25..75 of 100
    small = Box("headlights", 0.5, 0.5, 0.1, 0.1)  # 45..55, inside the big one
    ids, ignore = box_maps([small, big], 100, 100, 0.2)
    assert ids.dtype == np.uint8 and ids.shape == (100, 100)
    assert ids[50, 50] == 2 and ids[30, 30] == 1 and ids[10, 10] == 0  # the small one on top
    assert np.count_nonzero(ids == 2) == 100
    assert ignore[15, 15] and not ignore[14, 14]  # 25 - 0.2 * 50 = 15
    assert ignore[ids > 0].all()


def test_every_kind_of_source_becomes_samples(tmp_path):
    manifest = mixed_sources(tmp_path)
    reports = training_reports(manifest)
    assert [r.name for r in reports] == ["boxes", "free", "masks", "train-only"]
    by_id = {p.id: p for p in prepare_sources(reports, 32, progress=False)}
    sun, dark = by_id["boxes/sun"], by_id["boxes/dark"]
    assert sun.kind == "boxes" and sun.boxes is not None and sun.ignore is not None
    assert set(np.unique(sun.boxes)) == {0, 1, 2} and not sun.mask.any()
    assert dark.kind == "clear" and dark.boxes is None and not dark.mask.any()
    assert by_id["free/white_wall"].kind == "clear"
    assert by_id["masks/a"].kind == "mask" and by_id["masks/a"].mask.any()
    # a recipe that counts only the sun: the headlight is no glare
    only_sun = {p.id: p for p in prepare_sources(reports, 32, classes={"sun"}, progress=False)}
    assert only_sun["boxes/sun"].boxes is not None
    assert set(np.unique(only_sun["boxes/sun"].boxes)) == {0, 1}
    left = training_reports(manifest, leave_out=["boxes", "train-only"])
    assert [r.name for r in left] == ["free", "masks"]
    with pytest.raises(DatasetError, match="no source named"):
        training_reports(manifest, leave_out=["nope"])


def test_a_batch_carries_the_boxes_and_leaves_their_surround_out(tmp_path):
    model, tc = _tiny(1)
    reports = training_reports(mixed_sources(tmp_path))
    items = {p.id: p for p in prepare_sources(reports, 64, progress=False)}
    pick = [items["boxes/sun"], items["masks/a"]]
    cfg = replace(tc, crop=64, negative_crops=0.0, scale_min=1.0, scale_max=1.0)
    batch = make_batch(pick, model, cfg, augmenter(cfg), np.random.default_rng(0))
    assert batch.box_ids is not None and batch.known is not None and batch.dense is not None
    assert batch.dense.tolist() == [False, True]
    assert batch.box_ids.shape == (2, 64, 64) and batch.box_ids[1].max() == 0
    assert batch.box_ids[0].max() >= 1
    inside = batch.box_ids[0] > 0
    assert not batch.known[0, 0][inside].any() and batch.known[1].all()
    assert not batch.y[0].any()  # outside the boxes: no glare
    # a batch of mask frames only is what it always was
    plain = make_batch([items["masks/a"]] * 2, model, cfg, augmenter(cfg), np.random.default_rng(0))
    assert plain.box_ids is None and plain.known is None


def test_a_box_frames_soft_target_is_the_teachers_map_not_its_empty_mask(tmp_path):
    """Distilling on box frames: their mask is empty (nothing said inside the boxes), so the
    soft target is the teachers' map carried with the crop, also on a brightened crop, and
    the boxes still come along; a mask frame's is its teachers' map as before."""
    model, tc = _tiny(1)
    reports = training_reports(mixed_sources(tmp_path))
    items = {p.id: p for p in prepare_sources(reports, 64, progress=False)}
    pick = [items["boxes/sun"], items["masks/a"]]
    teacher = {}
    for p in pick:
        m = np.zeros(p.image.shape[:2], np.float32)
        m[8:24, 8:24] = 0.9  # where the sun is
        teacher[p.id] = m
    for overexpose in (0.0, 1.0):
        cfg = replace(
            tc, crop=64, negative_crops=0.0, scale_min=1.0, scale_max=1.0, overexpose=overexpose
        )
        b = make_batch(pick, model, cfg, augmenter(cfg), np.random.default_rng(0), teacher)
        assert b.soft is not None and b.box_ids is not None and b.box_ids[0].max() >= 1
        assert not b.y[0].any()  # the box frame's mask says nothing
        assert b.soft[0].max() == pytest.approx(0.9) and b.soft[0].sum() > 100
        counts = np.bincount(b.box_ids[0].ravel())
        sun = b.box_ids[0] == int(np.argmax(counts[1:]) + 1)  # the larger box: the sun
        assert b.soft[0, 0][sun].mean() > 0.5  # the teacher's map lies on the sun's box
        if overexpose == 0.0:
            assert b.soft[1].max() == pytest.approx(0.9)  # the mask frame's: the map
        else:
            assert np.array_equal(b.soft[1], b.y[1])  # brightened: its own mask


def test_veiling_glare_is_taught_on_clear_crops_only(tmp_path):
    """veiling=1: every clear crop (a glare-free frame) carries veiling glare and its mask;
    box frames and crops with glare stay as they were; veiling=0 draws nothing, so older
    recipes' batches are unchanged."""
    model, tc = _tiny(1)
    reports = training_reports(mixed_sources(tmp_path))
    items = {p.id: p for p in prepare_sources(reports, 64, progress=False)}
    free = next(v for k, v in items.items() if k.startswith("free/"))
    pick = [free, items["boxes/sun"], items["masks/a"]]
    cfg = replace(tc, crop=64, negative_crops=0.0, scale_min=1.0, scale_max=1.0)

    def batch(veiling):
        c = replace(cfg, veiling=veiling)
        return make_batch(pick, model, c, augmenter(c), np.random.default_rng(0))

    plain, zero, veiled = batch(0.0), batch(0.0), batch(1.0)
    assert np.array_equal(plain.x, zero.x) and np.array_equal(plain.y, zero.y)
    assert not plain.y[0].any() and veiled.y[0].any()  # the clear frame now has glare
    assert veiled.x[0, :3].mean() > plain.x[0, :3].mean()  # washed out toward white
    assert np.array_equal(veiled.y[1:], plain.y[1:])  # the box frame and the mask frame
    with pytest.raises(ValueError, match="veiling"):
        TrainConfig(veiling=1.5)


def test_teacher_only_frames_learn_from_the_teachers_map_alone(tmp_path):
    """teacher_only: a box frame and a clear frame become "taught": no box, no known pixel,
    no negative or brightened crop, the teachers' map their only target; the mask frame
    keeps its mask. A batch of taught crops costs exactly the distillation term."""
    from glaredet.losses import soft_bce
    from glaredet.training.data import taught
    from glaredet.training.loop import loss_of

    model, tc = _tiny(1)
    reports = training_reports(mixed_sources(tmp_path))
    items = {p.id: p for p in prepare_sources(reports, 64, progress=False)}
    free = next(v for k, v in items.items() if k.startswith("free/"))
    pick = taught([items["boxes/sun"], free, items["masks/a"]])
    assert [p.kind for p in pick] == ["taught", "taught", "mask"]
    assert pick[0].boxes is None and pick[0].ignore is None and pick[2] is items["masks/a"]
    teacher = {}
    for p in pick:
        m = np.zeros(p.image.shape[:2], np.float32)
        m[8:24, 8:24] = 0.9
        teacher[p.id] = m
    cfg = replace(
        tc,
        crop=64,
        scale_min=1.0,
        scale_max=1.0,
        negative_crops=1.0,  # never for a taught frame: it is always the frame itself
        overexpose=1.0,
        veiling=1.0,
        distill_weight=2.0,
        teachers="tiny",
        teacher_only=True,
    )
    b = make_batch(pick, model, cfg, augmenter(cfg), np.random.default_rng(0), teacher)
    assert b.known is not None and b.box_ids is not None and b.dense is not None
    assert b.dense.tolist() == [False, False, True]
    assert not b.known[:2].any() and not b.box_ids[:2].any() and not b.y[:2].any()
    assert b.soft is not None
    for k in (0, 1):  # the teachers' map, where the teacher put it
        assert b.soft[k].max() == pytest.approx(0.9) and b.soft[k].sum() > 100
    plain = replace(cfg, negative_crops=0.0, overexpose=0.0, veiling=0.0)
    b2 = make_batch(pick[:2], model, plain, augmenter(plain), np.random.default_rng(0), teacher)
    assert np.array_equal(b.x[:2, :3], b2.x[:, :3])  # untouched by the crops' changes
    logits = torch.randn(2, 1, 64, 64)
    want = 2.0 * soft_bce(logits, torch.from_numpy(b2.soft))
    assert float(loss_of(logits, b2, plain)) == pytest.approx(float(want), rel=1e-6)
    with pytest.raises(GlareDetError, match="needs their maps"):
        make_batch(pick, model, cfg, augmenter(cfg), np.random.default_rng(0))
    with pytest.raises(ValueError, match="teacher_only needs distillation"):
        TrainConfig(teacher_only=True)
    assert TrainConfig().identity() == TrainConfig(teacher_only=False).identity()


def test_a_teacher_only_student_trains_on_a_manifest(tmp_path):
    """A student of a trained teacher on a manifest's every source, teacher_only: it trains,
    says how many frames the teachers alone teach, and resumes bit-identically."""
    manifest = mixed_sources(tmp_path / "src")
    model, tc = _tiny(2)
    teacher = train(manifest, model, replace(tc, epochs=1), tmp_path / "t", progress=False)
    student = replace(tc, distill_weight=1.0, teachers="tiny", teacher_only=True)
    said: list[str] = []
    t = [teacher.out_dir]
    train(manifest, model, student, tmp_path / "a", progress=False, log=said.append, teacher_dirs=t)
    assert "teacher_only: 3 of 4 training frames learn from the teachers alone" in said

    def stop_after_first_epoch(msg: str) -> None:
        if '"epoch": 1' in msg:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(
            manifest,
            model,
            student,
            tmp_path / "b",
            False,
            progress=False,
            log=stop_after_first_epoch,
            teacher_dirs=t,
        )
    train(manifest, model, student, tmp_path / "b", resume=True, progress=False, teacher_dirs=t)
    a = load_file(str(tmp_path / "a" / "checkpoint.safetensors"))
    b = load_file(str(tmp_path / "b" / "checkpoint.safetensors"))
    assert all(np.array_equal(a[k], b[k]) for k in a)


# ------------------------------------------------------------------ training
def test_validation_holds_out_whole_groups_of_every_kind():
    from glaredet.training import Prepared
    from glaredet.training.data import split_grouped

    img, no = np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), bool)
    data = [Prepared(f"b/{i}", img, no, kind="boxes", group=f"b/g{i // 3}") for i in range(30)] + [
        Prepared(f"c/{i}", img, no, kind="clear", group=f"c/{i}") for i in range(20)
    ]
    tr, va = split_grouped(data, 0.2, seed=3)
    assert sorted(tr + va) == sorted(d.id for d in data) and not set(tr) & set(va)
    groups = {d.id: d.group for d in data}
    assert not {groups[i] for i in tr} & {groups[i] for i in va}  # no group on both sides
    assert sum(i.startswith("b/") for i in va) == 6  # 2 of 10 groups of 3
    assert sum(i.startswith("c/") for i in va) == 4
    assert split_grouped(data, 0.2, seed=3) == (tr, va)
    one = [Prepared(f"f/{i:02d}", img, no, kind="clear", group="f/folder") for i in range(20)]
    assert split_grouped(one, 0.2, seed=3)[1] == ["f/16", "f/17", "f/18", "f/19"]


def test_a_mixed_training_runs_records_its_sources_and_resumes_bit_identically(tmp_path):
    manifest = mixed_sources(tmp_path / "src")
    model, tc = _tiny(2)
    res = train(manifest, model, tc, tmp_path / "a", progress=False)
    assert len(res.history) == 2
    info = json.loads((tmp_path / "a" / "config.json").read_text())["training"]
    assert info["sources"] == {"boxes": 2, "free": 1, "masks": 1, "train-only": 1}
    assert info["frames_by_kind"] == {"mask": 1, "boxes": 1, "clear": 3}
    # a share of every kind's groups is held out: of 3 clear frames one, of the single
    # mask and box frames none (a kind keeps at least one frame to train on)
    clear = {"boxes/dark", "free/white_wall", "train-only/white_wall"}
    assert len(info["val_ids"]) == 1 and set(info["val_ids"]) <= clear
    assert info["train_ids"] == 4
    train_stopped_after_first_epoch(manifest, model, tc, tmp_path / "b")
    train(manifest, model, tc, tmp_path / "b", resume=True, progress=False)
    a = load_file(str(tmp_path / "a" / "checkpoint.safetensors"))
    b = load_file(str(tmp_path / "b" / "checkpoint.safetensors"))
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_masked_frames_repeat_in_each_epoch_and_one_repeat_changes_nothing(tmp_path):
    """mask_repeats draws each drawn-mask frame that many times an epoch (box and clear
    frames once); 1, the default, is the recipes' identity and training as before."""
    from glaredet.training.data import Prepared
    from glaredet.training.loop import epoch_pool

    img, no = np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), bool)
    data = [Prepared(str(i), img, no, kind=k) for i, k in enumerate("mcmbm")]
    data = [replace(d, kind={"m": "mask", "c": "clear", "b": "boxes"}[d.kind]) for d in data]
    assert epoch_pool(data, 1).tolist() == [0, 1, 2, 3, 4]
    assert sorted(epoch_pool(data, 3).tolist()) == [0, 0, 0, 1, 2, 2, 2, 3, 4, 4, 4]
    assert TrainConfig().identity() == TrainConfig(mask_repeats=1).identity()
    assert TrainConfig(mask_repeats=2).identity() != TrainConfig().identity()
    for bad in (0, 1.5, 101):
        with pytest.raises(ValueError, match="mask_repeats"):
            TrainConfig(mask_repeats=bad)  # type: ignore[arg-type]
    manifest = mixed_sources(tmp_path / "src")
    model, tc = _tiny(1)
    seen: list[int] = []
    import glaredet.training.loop as loop

    real = loop.make_batch

    def counting(items, *a, **kw):
        seen.extend(1 for d in items if d.kind == "mask")
        return real(items, *a, **kw)

    loop.make_batch = counting
    try:
        train(manifest, model, replace(tc, mask_repeats=3), tmp_path / "r", progress=False)
    finally:
        loop.make_batch = real
    assert len(seen) == 3  # the one masked frame, three times in the epoch (1 with 1)


def test_train_command_leaves_out_a_source(tmp_path, capsys):
    manifest = mixed_sources(tmp_path / "src")
    out = tmp_path / "m"
    args = ["train", "--data", str(manifest), "--recipe", "tiny", "--out", str(out)]
    assert main([*args, "--leave-out", "masks,train-only", "--threads", "1"]) == 0
    info = json.loads((out / "config.json").read_text())["training"]
    assert info["left_out"] == ["masks", "train-only"] and "masks" not in info["sources"]
    assert main([*args[:-1], str(tmp_path / "n"), "--leave-out", "nope"]) != 0
    assert "no source named ['nope']" in capsys.readouterr().err
    assert not (tmp_path / "n").exists()


def test_a_manifest_source_with_a_bad_label_is_refused_before_training(tmp_path, capsys):
    manifest = mixed_sources(tmp_path / "src")
    (tmp_path / "src" / "boxes" / "labels" / "dark.txt").write_text("1 0.5 0.5 0.1\n")
    specs = {s.name: s for s in read_manifest(manifest)}
    assert any(p.kind == "bad label" for p in read_source(specs["boxes"]).problems)
    out = tmp_path / "m"
    code = main(["train", "--data", str(manifest), "--recipe", "tiny", "--out", str(out)])
    assert code != 0 and "bad label" in capsys.readouterr().err and not out.exists()


# ------------------------------------------------------------------ leave-source-out
def test_the_plan_scores_each_source_by_a_model_that_never_saw_it(tmp_path):
    from glaredet.training.leaveout import plan

    manifest = mixed_sources(tmp_path)
    with manifest.open("a") as fh:
        fh.write('[[source]]\nname = "judged-only"\nkind = "frames"\npath = "free"\n')
        fh.write('role = "eval"\n')
    got = {h.source: (h.model_dir.name, h.left_out) for h in plan(manifest, tmp_path / "w")}
    assert got == {
        "boxes": ("without-boxes", ("boxes",)),
        "free": ("without-free", ("free",)),
        "masks": ("without-masks", ("masks",)),
        "judged-only": ("all", ()),  # no model saw it: the one trained on every source
    }


def test_eval_leave_source_out_trains_once_and_reuses_its_models(tmp_path, capsys):
    manifest = mixed_sources(tmp_path / "src")
    work, out = tmp_path / "work", tmp_path / "out"
    args = ["eval", str(manifest), "--leave-source-out", "--recipe", "tiny"]
    args += ["--work", str(work), "--out", str(out), "--threads", "1"]
    assert main(args) == 0
    doc = json.loads((out / "tiny-leave-source-out.json").read_text())
    by = {r["name"]: r["scored_by"] for r in doc["sources"]}
    assert by == {"boxes": "without-boxes", "free": "without-free", "masks": "without-masks"}
    for name in by:
        info = json.loads((work / f"without-{name}" / "config.json").read_text())["training"]
        assert info["left_out"] == [name] and name not in info["sources"]
    assert "never saw it" in (out / "tiny-leave-source-out.md").read_text()
    stamp = (work / "without-boxes" / "model.safetensors").stat().st_mtime_ns
    assert main([*args, "--force"]) == 0  # finished models are reused, not retrained
    assert (work / "without-boxes" / "model.safetensors").stat().st_mtime_ns == stamp
    assert main([*args, "--no-frame-score"]) == 0  # the hand-set checks decide
    assert (out / "tiny-leave-source-out-no-score.json").is_file()
    capsys.readouterr()
    assert main([*args, "--score-checks"]) != 0  # tiny fits no frame score
    assert "has no learned frame score" in capsys.readouterr().err
    assert not (out / "tiny-leave-source-out-score-checks.json").exists()
    with pytest.raises(SystemExit) as stop:  # argparse: one of the two
        main([*args, "--score-checks", "--no-frame-score"])
    assert stop.value.code == 2
    other = [*args[:4], "default", *args[5:], "--force"]  # another recipe, same --work
    assert main(other) != 0
    assert "another recipe, other sources or another --init" in capsys.readouterr().err
    assert main([*args, "--force", "--model", "fast"]) != 0


def test_leave_source_out_students_learn_from_the_teacher_that_left_out_the_same(tmp_path, capsys):
    """--teacher-work: each held-out student (32 px) distils from the teacher's model of
    the same name (48 px), which left out the same source; a teacher that saw the source,
    or none at all, is refused."""
    import shutil

    from glaredet.training import write_recipe
    from glaredet.training.leaveout import HeldOut, held_out_teachers

    manifest = mixed_sources(tmp_path / "src")
    teachers, students, out = tmp_path / "t", tmp_path / "s", tmp_path / "out"
    common = ["eval", str(manifest), "--leave-source-out", "--out", str(out), "--threads", "1"]
    assert main([*common, "--recipe", "tiny", "--work", str(teachers)]) == 0
    m, t = RECIPES["tiny"]
    recipe = write_recipe(
        tmp_path / "student.json",
        "student",
        replace(m, input_size=32),
        replace(t, crop=24, distill_weight=1.0, teachers="tiny"),
    )
    args = [*common, "--recipe", str(recipe), "--work", str(students)]
    assert main([*args, "--teacher-work", str(teachers)]) == 0
    for name in ("boxes", "free", "masks"):
        info = json.loads((students / f"without-{name}" / "config.json").read_text())
        assert info["training"]["teacher_dirs"] == [str(teachers / f"without-{name}")]
        assert info["model"]["input_size"] == 32
    shutil.copytree(teachers / "without-boxes", tmp_path / "x" / "without-free")
    held = HeldOut("free", students / "without-free", ("free",))
    with pytest.raises(GlareDetError, match=r"left out \['boxes'\], its student \['free'\]"):
        held_out_teachers(held, [tmp_path / "x"])
    with pytest.raises(GlareDetError, match="no teacher model at"):
        held_out_teachers(held, [tmp_path / "nowhere"])
    capsys.readouterr()
    fresh = [*common, "--recipe", str(recipe), "--work", str(tmp_path / "s2"), "--force"]
    assert main([*fresh, "--teacher-work", str(tmp_path / "nowhere")]) != 0
    assert "no teacher model at" in capsys.readouterr().err


def test_fine_tuning_starts_from_a_shipped_models_weights(tmp_path, capsys):
    from glaredet.detector import pretrained_dir

    manifest = mixed_sources(tmp_path / "src")
    out = tmp_path / "mine"
    args = ["train", "--init", "fast", "--data", str(manifest), "--out", str(out)]
    assert main([*args, "--epochs", "1", "--threads", "1"]) == 0
    info = json.loads((out / "config.json").read_text())["training"]
    assert info["init"].endswith("fast") and info["recipe"]["epochs"] == 1
    start = load_file(str(pretrained_dir("fast") / "model.safetensors"))
    tuned = load_file(str(out / "model.safetensors"))
    assert start.keys() == tuned.keys()
    floats = [k for k in start if not k.endswith("num_batches_tracked")]
    near = [k for k in floats if np.allclose(start[k], tuned[k], atol=0.05)]
    assert len(near) > 0.9 * len(floats)  # one short epoch moves the weights a little
    assert not all(np.array_equal(start[k], tuned[k]) for k in floats)
    assert main([*args[:-1], str(tmp_path / "x"), "--recipe", "tiny"]) != 0
    assert "is not the recipe's" in capsys.readouterr().err


def test_leave_source_out_fine_tunes_from_an_init_that_never_saw_the_judged_source(
    tmp_path, capsys
):
    """--init: each held-out model starts from the init model and records what it saw; an
    init that trained on the judged source is refused before anything is trained or
    written, and what a fine-tuned model saw includes its init's frames."""
    from glaredet.training.provenance import seen_by

    manifest = mixed_sources(tmp_path / "src")
    init, work, out = tmp_path / "init", tmp_path / "work", tmp_path / "out"
    train_args = ["train", "--data", str(manifest), "--recipe", "tiny", "--epochs", "1"]
    assert main([*train_args, "--leave-out", "boxes", "--out", str(init), "--threads", "1"]) == 0
    args = ["eval", str(manifest), "--leave-source-out", "--recipe", "tiny", "--init", str(init)]
    args += ["--work", str(work), "--out", str(out), "--threads", "1"]
    assert main([*args, "--sources", "boxes"]) == 0
    info = json.loads((work / "without-boxes" / "config.json").read_text())["training"]
    assert info["init"] == str(init) and info["left_out"] == ["boxes"]
    seen = seen_by(info)
    assert "masks/a" in seen.frames and "free/white_wall" in seen.frames  # the init's
    assert not any(f.startswith("boxes/") for f in seen.frames)
    capsys.readouterr()
    written = (out / "tiny-leave-source-out.json").read_bytes()
    assert main([*args, "--sources", "masks", "--force"]) != 0  # init trained on masks/a
    assert "trained on masks (a)" in capsys.readouterr().err
    assert not (work / "without-masks").exists()
    assert (out / "tiny-leave-source-out.json").read_bytes() == written
    assert main([*args[:5], *args[7:], "--sources", "boxes", "--force"]) != 0  # no init now
    assert "another --init" in capsys.readouterr().err
    # the same fine-tuning blended with its init: the finished model resumes and is blended
    import shutil

    from glaredet.training import write_recipe

    m, t = RECIPES["tiny"]
    half = write_recipe(tmp_path / "half.json", "half", m, replace(t, blend=0.5))
    shutil.copytree(work, tmp_path / "work2")
    blend = [*args[:4], str(half), *args[5:8], str(tmp_path / "work2"), *args[9:]]
    assert main([*blend, "--sources", "boxes", "--force"]) == 0
    info = json.loads((tmp_path / "work2" / "without-boxes" / "config.json").read_text())
    assert info["training"]["blend"]["share"] == 0.5
    capsys.readouterr()
    unblended = [*args[:8], str(tmp_path / "work2"), *args[9:], "--sources", "boxes", "--force"]
    assert main(unblended) != 0  # blended now: not the unblended recipe's model any more
    assert "another recipe" in capsys.readouterr().err
    assert main(["eval", str(manifest), "--model", "fast", "--init", str(init), "--out",
                 str(out)]) != 0  # fmt: skip
    assert "needs --leave-source-out" in capsys.readouterr().err


def _set_training(model_dir, training):
    doc = json.loads((model_dir / "config.json").read_text())
    doc["training"] = {"recipe": doc["training"]["recipe"], **training}
    (model_dir / "config.json").write_text(json.dumps(doc))


def test_what_a_model_saw_follows_its_init_chain_and_its_dataset_version(tmp_path):
    from glaredet.training.provenance import lineage, refuse_init_that_saw, seen_by

    first = {"dataset_version": "maesfahani/glaredetection@27d26f9", "val_ids": ["try_001"]}
    second = {"trained_on": ["boxes/sun"], "val_ids": [], "init_training": lineage(first)}
    seen = seen_by({"trained_on": [], "init_training": lineage(second)})
    assert seen.frames == {"boxes/sun", "try_001"} and seen.complete
    assert seen.datasets == {"maesfahani/glaredetection@27d26f9"}
    assert not seen_by({"init_training": {"val_ids": ["x"]}, "trained_on": []}).complete
    model = tmp_path / "m"
    model_src = mixed_sources(tmp_path / "src")
    assert main(["train", "--data", str(model_src), "--recipe", "tiny", "--epochs", "1",
                 "--out", str(model), "--threads", "1"]) == 0  # fmt: skip
    _set_training(model, {"trained_on": [], "init_training": lineage(second)})
    with pytest.raises(GlareDetError, match=r"trained on release \(maesfahani"):
        refuse_init_that_saw(model, "release", ["try_009"], "maesfahani/glaredetection@27d26f9")
    with pytest.raises(GlareDetError, match=r"trained on boxes \(sun\)"):
        refuse_init_that_saw(model, "boxes", ["sun", "dark"])
    refuse_init_that_saw(model, "free", ["white_wall"])  # never saw it: no error
    _set_training(model, {"val_ids": []})
    with pytest.raises(GlareDetError, match="does not record the frames it trained on"):
        refuse_init_that_saw(model, "free", ["white_wall"])


# ------------------------------------------------------------------ out of fold
def test_eval_scores_each_frame_with_the_fold_model_that_never_saw_it(tmp_path, capsys):
    from glaredet.detector import GlareDetector
    from glaredet.evaluate import OutOfFold
    from tests.helpers import make_synthetic_dataset

    data = make_synthetic_dataset(tmp_path / "release", n=6)
    model, tc = _tiny(1)
    halves = [[f"try_{i:03d}" for i in range(3)], [f"try_{i:03d}" for i in range(3, 6)]]
    dirs = [tmp_path / "cv" / f"fold_{k}" for k in range(2)]
    for k, d in enumerate(dirs):  # fold k holds out halves[k]: it trains on the other half
        train(data, model, tc, d, ids=halves[1 - k], progress=False)
    folds = OutOfFold(
        [(GlareDetector.load(d, backend="torch"), frozenset(halves[1 - k]))
         for k, d in enumerate(dirs)]
    )  # fmt: skip
    assert folds.for_frame("release", "try_001") is folds.models[0][0]
    assert folds.for_frame("release", "try_004") is folds.models[1][0]
    manifest = tmp_path / "m.toml"
    manifest.write_text('[[source]]\nname = "release"\nkind = "release"\npath = "release"\n')
    out = tmp_path / "out"
    args = ["eval", str(manifest), "--out", str(out), "--backend", "torch", "--fold-models"]
    assert main([*args, *map(str, dirs)]) == 0
    doc = json.loads((out / "cv-out-of-fold.json").read_text())  # named by its folder
    assert doc["sources"][0]["frames"] == 6 and doc["sources"][0]["scored_by"]
    capsys.readouterr()
    assert main([*args, str(dirs[0]), "--force"]) != 0  # fold 0 alone saw try_003..5
    assert "every fold model saw try_003" in capsys.readouterr().err


def test_a_lab_cvs_fold_models_are_named_by_their_recipe_not_their_representations(tmp_path):
    from glaredet.cli.evaluation import _cv_name

    assert _cv_name(tmp_path / "cv" / "fold_0") == "cv"
    lab = tmp_path / "cv_models" / "default-then-mixed-b30" / "rgb+photometric" / "fold_3"
    assert _cv_name(lab) == "default-then-mixed-b30"
    assert _cv_name(tmp_path / "my+run" / "fold_0") == "my+run"  # not representations
