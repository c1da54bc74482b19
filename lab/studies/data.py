"""How much F1 does a doubling of the annotated images buy, and how many would 0.60 take?

The learning curve of ``default-r256``: its three seeds train on every training image of
each fold (about 175 of the 199, validation included), and the probes of the family with a
``train_share`` below 1 (:attr:`glaredet.training.TrainConfig.train_share`;
``default-r256-half``: half the images, twice the epochs, so as many steps; ``-quarter``;
a probe's other seeds, ``study_seeds.PROBE_SEEDS``, count as more trainings of its point)
on a seeded share of them. The test folds are the same whatever the share, so every point
is scored on the same 199 images. Per share: the mean per-image F1 under Otsu +
out-of-fold floor (``cv_floor``, the headline) and plain Otsu (the paper's rule), which
need the assembled CV file, and under each fold's own floor (``fold``, the fold records;
the only rule of a probe with some folds, or of a second seed whose file waits for its
fold models); its difference from the
full share, with a standard error over trainings (``study_seeds.spread``,
:func:`lab.compare.seed_spread`); the gain per doubling of the images; and, if that
gain held for every further doubling (learning curves level off in the end, so these are
the fewest), how many doublings and images the target F1 would need. With two shares or
more, also the weighted straight line through every point (:func:`fit`; per rule, the
shares with all eight folds under it), the gain of each segment between neighbouring
points, and whether the curve flattens or steepens toward more images.

Needs only the committed results (no dataset, no models; seconds). Run: ``python
lab/studies/data.py``. Writes ``results/study_data.json`` and
``results/figures/study_data.png`` (F1 against the training images, log scale, with the
straight line through the points carried to the target, per rule; the shares whose eight
folds are all done) and prints Markdown tables.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from glaredet.io import atomic_open, write_json
from glaredet.training import share_of_ids
from lab.studies import seeds as ss

ROOT = Path(__file__).resolve().parents[2]

# the headline rule and the paper's; a probe of a few folds has only its folds' own floors
RULES = ("cv_floor", "otsu")
# every rule a line is fitted under: each fold's own floor too, which counts the trainings
# whose CV files are not assembled (a second seed finished on another checkout)
FIT_RULES = (*RULES, "fold")
PAPER_F1 = 0.4927  # the paper's best, RGB + photometric (Table I)


def _fold_records(results: Path, name: str) -> list[dict[str, Any]]:
    d = results / (ss.BASE if name == "" else f"{ss.BASE}_{name}") / "parts" / ss.COMBO
    return [json.loads(p.read_text()) for p in sorted(d.glob("fold_*.json"))]


def _every_id(results: Path) -> set[str]:
    """Every test id of the baseline's fold records (its eight folds cover the images)."""
    return _baseline(results)[0]


def _baseline(results: Path) -> tuple[set[str], list[int]]:
    """Every test id and every fold of the baseline's fold records, read once."""
    records = _fold_records(results, "")
    return {i for r in records for i in r["test_ids"]}, sorted({int(r["fold"]) for r in records})


def training_images(results: Path, name: str, every: set[str] | None = None) -> tuple[float, float]:
    """The training images (validation included) per fold, averaged over the folds that
    ``name`` (``""`` for the baseline) has trained, and its ``train_share``.

    The ids are rebuilt as training does: every test id of the baseline's eight folds
    (``every``, read from ``results`` when not given) less the fold's own, then
    :func:`glaredet.training.share_of_ids` with the recipe's seed."""
    every = _every_id(results) if every is None else every
    counts, share = [], 1.0
    for r in _fold_records(results, name):
        train = r["recipe"]["train"]
        share = float(train.get("train_share", 1.0))
        ids = sorted(every - set(r["test_ids"]))
        counts.append(len(share_of_ids(ids, share, int(train["seed"]))))
    if not counts:
        raise ValueError(f"no fold records for {name or 'the baseline'} under {results}")
    return sum(counts) / len(counts), share


def family(results: Path, every: set[str] | None = None) -> dict[str, tuple[float, float]]:
    """``(training images per fold, train_share)`` of the baseline (key ``""``) and of each
    probe of the family trained on a share of the images (``train_share`` < 1), in one
    pass over the fold records (``every``: the baseline's test ids, read when not given)."""
    every = _every_id(results) if every is None else every
    out = {"": training_images(results, "", every)}
    for name in ss.probes(results):
        n, share = training_images(results, name, every)
        if share < 1.0:
            out[name] = (n, share)
    return out


def shares(results: Path) -> list[str]:
    """The probes of the family trained on a share of the images (``train_share`` < 1)."""
    return [n for n in family(results) if n]


def _needed(
    base: float, gain: float, gain_se: float, n_full: float, target: float
) -> dict[str, Any]:
    """The doublings from ``n_full`` images (F1 ``base``) and the images ``target`` needs at
    ``gain`` a doubling, and at the gain plus 2 se; None where the gain is not positive."""
    out: dict[str, Any] = {}
    for key, g in (("", gain), ("_at_gain_plus_2se", gain + 2 * gain_se)):
        k = (target - base) / g if g > 0 else None
        out["doublings_needed" + key] = None if k is None else round(k, 2)
        out["images_needed" + key] = None if k is None else round(n_full * 2**k)
    return out


def _curve(
    n_full: float, n: float, diff: float, se: float, base: float, target: float
) -> dict[str, Any]:
    """The gain per doubling from the share's F1 ``diff`` below the full share's, and the
    doublings and images ``target`` needs at that gain, and at the gain plus 2 se."""
    if not 0 < n < n_full:
        raise ValueError(f"a share must train on fewer images than the full {n_full:g}, got {n:g}")
    doublings = math.log2(n_full / n)
    gain, gain_se = -diff / doublings, se / doublings
    out: dict[str, Any] = {"gain_per_doubling": round(gain, 4), "gain_std_error": round(gain_se, 4)}
    out.update(_needed(base, gain, gain_se, n_full, target))
    return out


def _complete(rows: dict[str, Any], rule: str, folds: list[int]) -> dict[str, Any]:
    """The shares whose ``rule`` covers every fold of the baseline (a share still training
    has some folds' own floors: in the table, not on the line)."""
    return {n: row for n, row in rows.items() if rule in row and row[rule]["folds"] == folds}


def fit(rows: dict[str, Any], rule: str, n_full: float, target: float) -> dict[str, Any] | None:
    """The straight line (F1 against log2 of the training images) through the full share
    and every share that holds ``rule``, or None with fewer than two shares.

    Weighted least squares: the full share's point is three trainings' mean (variance
    s^2 / 3, s the full share's one-training std), each share's its trainings' (s_i^2 / k
    for k trainings: the probe and its seeds, ``study_seeds.PROBE_SEEDS``; s_i the share's
    own one-training std where its k >= 2 trainings differ, else s), so the slope's
    standard error is over trainings as ``_curve``'s. Also the gain of each segment
    between neighbouring points and ``flattening``, the last segment's gain less the
    first's (negative where the curve flattens toward more images), with its standard
    error (the segments share their middle point)."""
    names = sorted(
        (n for n, row in rows.items() if rule in row), key=lambda n: rows[n]["training_images"]
    )
    if len(names) < 2:
        return None
    for a, b in itertools.pairwise(names):
        if rows[a]["training_images"] == rows[b]["training_images"]:
            raise ValueError(
                f"{a} and {b} train on as many images: name one as the other's seed in "
                "study_seeds.PROBE_SEEDS, so that they count as two trainings of one point"
            )
    s = rows[names[0]][rule]["one_training_std"]
    xs = [math.log2(rows[n]["training_images"]) for n in names] + [math.log2(n_full)]
    ys = [rows[n][rule]["f1"] for n in names] + [rows[names[0]][rule]["full_f1"]]
    var = [rows[n][rule]["training_std"] ** 2 / rows[n][rule]["trainings"] for n in names]
    var += [s**2 / len(ss.SEEDS)]
    # where every training agrees exactly, plain least squares (and standard errors of 0)
    w = [1 / v if s > 0 else 1.0 for v in var]
    xm = sum(wi * x for wi, x in zip(w, xs, strict=True)) / sum(w)
    ym = sum(wi * y for wi, y in zip(w, ys, strict=True)) / sum(w)
    sxx = sum(wi * (x - xm) ** 2 for wi, x in zip(w, xs, strict=True))
    gain = sum(wi * (x - xm) * (y - ym) for wi, x, y in zip(w, xs, ys, strict=True)) / sxx
    gain_se = 0.0 if s == 0 else math.sqrt(1 / sxx)
    at_full = ym + gain * (math.log2(n_full) - xm)
    out: dict[str, Any] = {
        "shares": names,
        "gain_per_doubling": round(gain, 4),
        "gain_std_error": round(gain_se, 4),
        "fitted_full_f1": round(at_full, 4),
    }
    out.update(_needed(at_full, gain, gain_se, n_full, target))
    segments, coefs = [], []
    for i in range(len(xs) - 1):
        d = xs[i + 1] - xs[i]
        c = [0.0] * len(xs)
        c[i], c[i + 1] = -1 / d, 1 / d
        coefs.append(c)
        se = math.sqrt(sum(ci**2 * v for ci, v in zip(c, var, strict=True)))
        segments.append(
            {
                "from": names[i],
                "to": names[i + 1] if i + 1 < len(names) else "full",
                "gain_per_doubling": round((ys[i + 1] - ys[i]) / d, 4),
                "std_error": round(se, 4),
            }
        )
    out["segments"] = segments
    c = [a - b for a, b in zip(coefs[-1], coefs[0], strict=True)]
    out["flattening"] = {
        "difference": round(sum(ci * y for ci, y in zip(c, ys, strict=True)), 4),
        "std_error": round(math.sqrt(sum(ci**2 * v for ci, v in zip(c, var, strict=True))), 4),
    }
    return out


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", default=str(ROOT / "results"), help="the CV results")
    ap.add_argument("--out", default=str(ROOT / "results" / "study_data.json"))
    ap.add_argument("--figure", default=str(ROOT / "results" / "figures" / "study_data.png"))
    ap.add_argument("--target", type=float, default=ss.TARGET_F1)
    args = ap.parse_args(argv)
    results = Path(args.results)
    ss.reread()

    every, folds = _baseline(results)
    sizes = family(results, every)
    n_full = sizes.pop("")[0]
    rows: dict[str, Any] = {}
    for name, (n, share) in sizes.items():
        by_rule: dict[str, dict[str, Any]] = {}
        for rule in FIT_RULES:
            r = ss.spread(results, name, rule)
            if r is None:
                continue
            by_rule[rule] = {
                "f1": r["probe"],
                "full_f1": r["baseline"],
                "difference": r["difference"],
                "std_error": r["std_error"],
                "one_training_std": r["one_training_std"],
                # one training's std at this share: its own trainings' where it has two
                # or more that differ (fewer images spread wider), else the full share's
                "training_std": r["probe_training_std"] or r["one_training_std"],
                "trainings": len(r["probe_each"]),
                "folds": r["folds"],
                **{m: r[m]["difference"] for m in ss.SIDE_METRICS if m in r},
                **_curve(n_full, n, r["difference"], r["std_error"], r["baseline"], args.target),
            }
        if by_rule:
            rows[name] = {"train_share": share, "training_images": round(n, 1), **by_rule}
    res = {
        "combo": ss.COMBO,
        "target": args.target,
        "full": {"recipes": list(ss.SEEDS), "training_images": round(n_full, 1)},
        "shares": rows,
        "fit": {
            r: f
            for r in FIT_RULES
            if (f := fit(_complete(rows, r, folds), r, n_full, args.target)) is not None
        },
    }
    write_json(Path(args.out), res)
    print(markdown(res))
    print(f"wrote {args.out}")
    if any(rule in row for row in rows.values() for rule in RULES):
        print(f"wrote {figure(res, Path(args.figure))}")
    return res


def markdown(res: dict[str, Any]) -> str:
    t = res["target"]
    lines = [
        f"| recipe | rule | training images | F1 | the full share's F1 (3 seeds, "
        f"{res['full']['training_images']:g} images) | minus the full share | std. error "
        f"(trainings) | gain per doubling | doublings to {t:.2f} (at the gain + 2 se) | "
        f"images to {t:.2f} |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, row in res["shares"].items():
        for rule in FIT_RULES:
            if rule not in row:
                continue
            r = row[rule]

            def cell(key: str, fmt: str, r: dict[str, Any] = r) -> str:
                return "—" if r[key] is None else format(r[key], fmt)

            p = "_at_gain_plus_2se"
            doublings = f"{cell('doublings_needed', '.1f')} ({cell('doublings_needed' + p, '.1f')})"
            images = f"{cell('images_needed', ',d')} ({cell('images_needed' + p, ',d')})"
            lines.append(
                f"| `default-r256-{name}` | {rule} | {row['training_images']:g} | "
                f"{r['f1']:.4f} | {r['full_f1']:.4f} | {r['difference']:+.4f} | "
                f"{r['std_error']:.4f} | {r['gain_per_doubling']:+.4f} | {doublings} | {images} |"
            )
    if res["fit"]:
        lines += [
            "",
            f"| rule | line through | gain per doubling | std. error | fitted full-share F1 | "
            f"images to {t:.2f} (at the gain + 2 se) | segment gains, fewest images first | "
            "last segment's gain less the first's |",
            "|---|---|---:|---:|---:|---:|---|---:|",
        ]
        for rule, f in res["fit"].items():
            at2 = f["images_needed_at_gain_plus_2se"]
            images = "—" if f["images_needed"] is None else format(f["images_needed"], ",d")
            images += " (" + ("—" if at2 is None else format(at2, ",d")) + ")"
            segs = "; ".join(
                f"{g['from']} to {g['to']} {g['gain_per_doubling']:+.4f} ± {g['std_error']:.4f}"
                for g in f["segments"]
            )
            fl = f["flattening"]
            lines.append(
                f"| {rule} | {', '.join(f['shares'])}, full | {f['gain_per_doubling']:+.4f} | "
                f"{f['gain_std_error']:.4f} | {f['fitted_full_f1']:.4f} | {images} | {segs} | "
                f"{fl['difference']:+.4f} ± {fl['std_error']:.4f} |"
            )
    return "\n".join(lines)


def figure(res: dict[str, Any], path: Path) -> Path:
    """Per rule (:data:`FIT_RULES`; a share still running is in the table only, and each
    fold's own floor is drawn with its fitted line only), F1 against the training images
    (log 2 scale): the full share's three seeds
    (mean, ± 2 standard errors of three trainings' mean) and each share (± 2 standard
    errors of its trainings' mean, from its own spread where it has two trainings), the straight
    line from the share nearest the full one carried on to the target (dashed) or, with
    two shares or more, the segments between the points and the fitted line (:func:`fit`)
    carried on to the target, the target and the paper's best. Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_full = res["full"]["training_images"]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    colours = {"cv_floor": "#1f4e79", "otsu": "#e67e22", "fold": "#7f8c8d"}
    labels = {
        "cv_floor": "Otsu + out-of-fold floor",
        "otsu": "plain Otsu (the paper's rule)",
        "fold": "each fold's own floor (the fold records)",
    }
    reach, ticks = n_full, [n_full]  # in the order of the rules: the headline's first
    for rule, colour in colours.items():
        # each fold's own floor where it has its line (the shares with all eight folds)
        on_line = res["fit"].get(rule, {}).get("shares", [])
        pts = [
            (row["training_images"], row[rule])
            for name, row in res["shares"].items()
            if rule in row and (rule != "fold" or name in on_line)
        ]
        if not pts:
            continue
        full = pts[0][1]
        xs = [n_full] + [n for n, _ in pts]
        ys = [full["full_f1"]] + [r["f1"] for _, r in pts]
        errs = [2 * full["one_training_std"] / math.sqrt(len(res["full"]["recipes"]))] + [
            2 * r["training_std"] / math.sqrt(r["trainings"]) for _, r in pts
        ]
        ax.errorbar(xs, ys, yerr=errs, fmt="o", color=colour, capsize=3, label=labels[rule])
        ticks += xs
        line = res["fit"].get(rule)
        if line is not None:  # the segments between the points, the fitted line dashed
            order = sorted(zip(xs, ys, strict=True))
            ax.plot([x for x, _ in order], [y for _, y in order], color=colour, lw=1)
            if line["images_needed"] is not None:
                lo, g = min(xs), line["gain_per_doubling"]
                hi = line["images_needed"]
                y_lo = line["fitted_full_f1"] - g * math.log2(n_full / lo)
                ax.plot([lo, hi], [y_lo, res["target"]], color=colour, lw=1, ls="--")
                reach = max(reach, hi)
                ticks.append(hi)
            continue
        n, r = min(pts, key=lambda p: abs(p[0] - n_full))  # the share nearest the full one
        if r["images_needed"] is not None:
            reach = max(reach, r["images_needed"])
            ticks.append(r["images_needed"])
            ax.plot([n, n_full], [r["f1"], full["full_f1"]], color=colour, lw=1)
            ax.plot(
                [n_full, r["images_needed"]],
                [full["full_f1"], res["target"]],
                color=colour,
                lw=1,
                ls="--",
            )
    ax.axhline(res["target"], color="#c0392b", lw=0.8, label=f"target {res['target']:.2f}")
    ax.axhline(PAPER_F1, color="black", lw=0.8, ls=":", label=f"the paper's best {PAPER_F1}")
    ax.set_xscale("log", base=2)
    ax.set_xlim(min(ticks) / 1.3, reach * 1.3)
    shown: list[float] = []
    for t in ticks:  # a label too near one shown (an earlier rule's) would overprint it
        if all(max(t, u) / min(t, u) >= 1.25 for u in shown):
            shown.append(t)
    shown.sort()
    ax.set_xticks(shown, [f"{t:.0f}" for t in shown])
    ax.minorticks_off()
    ax.set_xlabel("training images per fold (validation included; log scale)")
    ax.set_ylabel("per-image F1 over the test images")
    ax.set_title(
        "default-r256's learning curve: the line through the points carried to the target",
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":
    main()
