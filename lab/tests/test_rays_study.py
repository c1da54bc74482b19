"""The error kinds and the ray growth of lab/studies/rays.py on hand-made masks."""

from __future__ import annotations

import numpy as np
import pytest

from lab.studies import rays as sr


def _truth() -> np.ndarray:
    """60x60: a 20x20 core with a 1-px ray to the right, and a 4x4 region far away."""
    t = np.zeros((60, 60), bool)
    t[10:30, 10:30] = True
    t[20, 30:55] = True
    t[50:54, 5:9] = True
    return t


def test_error_kinds_each_fix_one_kind():
    t = _truth()
    pred = np.zeros_like(t)
    pred[8:32, 8:32] = True  # the core 2 px too far all round; most of the ray missed
    pred[40:44, 40:44] = True  # a region on no glare; the small region missed
    thin = t.copy()
    thin[10:30, 10:30] = False  # the ray
    thin[50:54, 5:9] = False
    k = sr.error_kinds(pred, t, thin)
    tp, fp_false = 400 + 2, 16  # the core and the ray's first 2 px
    fp_near = 24 * 24 - tp
    fn_ray, fn_missed = 25 - 2, 16

    def f1(tp_: int, fp: int, fn: int) -> float:
        return 2 * tp_ / (2 * tp_ + fp + fn)

    assert k["as_drawn"] == pytest.approx(f1(tp, fp_near + fp_false, fn_ray + fn_missed))
    assert k["no_false_regions"] == pytest.approx(f1(tp, fp_near, fn_ray + fn_missed))
    assert k["missed_regions_added"] == pytest.approx(
        f1(tp + fn_missed, fp_near + fp_false, fn_ray)
    )
    assert k["no_overreach"] == pytest.approx(f1(tp, fp_false, fn_ray + fn_missed))
    assert k["no_shortfall"] == pytest.approx(f1(tp + fn_ray, fp_near + fp_false, fn_missed))
    assert k["thin_glare_added"] == pytest.approx(f1(tp + fn_ray, fp_near + fp_false, fn_missed))


def test_grow_rays_adds_a_faint_ridge_that_touches_the_core_only():
    p = np.full((60, 60), 0.1, np.float32)
    p[10:30, 10:30] = 0.9  # the core
    p[20, 30:55] = 0.3  # a faint ray from it
    p[45, 5:40] = 0.3  # a faint line elsewhere
    core = p >= 0.6
    add = sr.grow_rays(p, core, radius=2, level=0.1)
    assert add[20, 30:55].all() and not add[45].any() and not (add & core).any()
    assert not sr.grow_rays(p, core, radius=2, level=0.25).any()  # the ridge stands 0.2 out
