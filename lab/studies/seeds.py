"""How far apart do two trainings of one recipe land, and which probe cleared that?

Every probe of the default-r256 family changes one field of ``default-r256`` (seed 1) and
is compared with it image by image (``python -m lab compare``), whose standard error counts
the images' noise, not the training's. ``default-r256`` was also trained with seeds 2 and
3 (``default-r256-s2``, ``-s3``: the same recipe otherwise), on all eight folds. This
study sets each probe against the three trainings (:func:`lab.compare.seed_spread`):
the probe's mean minus theirs, with a standard error from how far one training lands from
another, estimated from the folds (each fold is trained on its own). A probe with three
seeds of its own (``default-r256-thin``, ``-thin-s2``, ``-thin-s3``) counts as one recipe.

Scored under each fold's own floor (rule ``fold``, the fold records under ``parts/``; the
only rule a probe of a few folds has) and, for the full cross-validations, under the
headline Otsu + out-of-fold floor (``cv_floor``), in F1 and, where the records hold them,
in precision and recall (which way a probe moves the maps: wider maps, or a lower floor,
trade precision for recall). Needs only the committed results (no dataset, no models;
seconds). Run: ``python -m lab.studies.seeds``. Writes ``results/study_seeds.json``
and ``results/figures/study_seeds.png`` (each probe's F1 minus the seeds', with two
standard errors, beside one training's spread and the gain F1 0.60 needs) and prints two
Markdown tables (F1; precision and recall).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from glaredet.io import atomic_open, write_json
from lab.compare import (
    Records,
    SeedSpread,
    load_records,
    seed_spread_records,
)

ROOT = Path(__file__).resolve().parents[2]

# the project's target (issue 4), drawn on the figure as the gain it needs
TARGET_F1 = 0.60
COMBO = "rgb+photometric"
BASE = "cv_default_r256"
# the baseline's trainings: default-r256 with seeds 1, 2 and 3
SEEDS = (BASE, f"{BASE}_s2", f"{BASE}_s3")
# a probe's other trainings, counted with it as one recipe
PROBE_SEEDS = {"thin": ("thin_s2", "thin_s3"), "half": ("half_s2",), "quarter": ("quarter_s2",)}
RULES = ("fold", "cv_floor")
# reported beside F1, for the records that hold them
SIDE_METRICS = ("precision", "recall")


def probes(results: Path) -> list[str]:
    """The probes of the family stored under ``results``: ``cv_default_r256_<x>`` folders
    with at least one fold record, less the baseline's seeds and the probes' other seeds."""
    others = {s for v in PROBE_SEEDS.values() for s in v} | {"s2", "s3"}
    out = []
    for d in sorted(results.glob(f"{BASE}_*")):
        name = d.name[len(BASE) + 1 :]
        if name not in others and any((d / "parts" / COMBO).glob("fold_*.json")):
            out.append(name)
    return out


def _row(c: SeedSpread) -> dict[str, Any]:
    return {
        "images": c.n,
        "folds": sorted(c.per_fold),
        "baseline_each": [round(x, 4) for x in c.a_means],
        "baseline": round(c.mean_a, 4),
        "one_training_std": round(c.a_std, 4),
        # the probe's own spread, from its trainings (None for one: it counts as the seeds')
        "probe_training_std": round(c.b_std, 4) if math.isfinite(c.b_std) else None,
        "probe_each": [round(x, 4) for x in c.b_means],
        "probe": round(c.mean_b, 4),
        "difference": round(c.diff, 4),
        "std_error": round(c.se, 4),
        # None where every training agrees exactly (no spread to measure against)
        "z": round(c.z, 2) if math.isfinite(c.z) else None,
    }


def spread(results: Path, name: str, rule: str) -> dict[str, Any] | None:
    """One probe against the baseline's three trainings under ``rule``, or None when the
    probe's results do not hold that rule (a probe of a few folds has no ``cv_floor``).
    The probe's other seeds (:data:`PROBE_SEEDS`) count where their results hold the rule:
    a second training whose CV file is not assembled yet counts under ``fold`` alone."""
    names = (name, *PROBE_SEEDS.get(name, ()))

    def where(d: str) -> Path:
        return results / d / ("parts/" + COMBO if rule == "fold" else COMBO + ".json")

    a, b = [where(d) for d in SEEDS], [where(f"{BASE}_{x}") for x in names]
    b = b[:1] + [p for p in b[1:] if p.exists()]
    if not all(p.exists() for p in a + b):
        return None
    ra, rb = [_records(p) for p in a], [_records(p) for p in b]
    rows = [c for c in seed_spread_records(ra, rb) if c.rule == rule]
    if not rows:
        return None
    out = _row(rows[0])
    for metric in SIDE_METRICS:
        # hand-made or older records may hold F1 alone
        if all(metric in r for x in ra + rb for r in x[rule].values()):
            side = [c for c in seed_spread_records(ra, rb, metric) if c.rule == rule]
            out[metric] = {k: v for k, v in _row(side[0]).items() if k not in _SHARED}
    return out


@functools.cache
def _records(path: Path) -> Records:
    """:func:`lab.compare.load_records`, each result read once per run (the seeds'
    results are set against every probe)."""
    return load_records(path)


def reread() -> None:
    """Forget the results read so far, so that the next run reads them as they are now."""
    _records.cache_clear()


# the keys of a row that every metric of one probe and rule shares
_SHARED = ("images", "folds")


def markdown(res: dict[str, Any]) -> str:
    lines = [
        "| probe | rule | folds (images) | probe's F1 | the 3 seeds' F1 | minus the seeds | "
        "std. error (trainings) | z |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for name, by_rule in res["probes"].items():
        for rule, r in by_rule.items():
            seeds = f" ({len(r['probe_each'])} seeds)" if len(r["probe_each"]) > 1 else ""
            f = r["folds"]
            if len(f) == 1:
                folds = str(f[0])
            elif f == list(range(f[0], f[-1] + 1)):
                folds = f"{f[0]}-{f[-1]}"
            else:
                folds = ",".join(map(str, f))
            lines.append(
                f"| `default-r256-{name.replace('_', '-')}`{seeds} | {rule} | "
                f"{folds} ({r['images']}) | "
                f"{r['probe']:.4f} | {r['baseline']:.4f} | {r['difference']:+.4f} | "
                f"{r['std_error']:.4f} | {'—' if r['z'] is None else format(r['z'], '+.1f')} |"
            )
    side = [
        (name, rule, r)
        for name, by_rule in res["probes"].items()
        for rule, r in by_rule.items()
        if all(m in r for m in SIDE_METRICS)
    ]
    if side:
        lines += [
            "",
            "| probe | rule | "
            + " | ".join(f"{m} minus the seeds (z)" for m in SIDE_METRICS)
            + " |",
            "|---|---|" + "---:|" * len(SIDE_METRICS),
        ]
        for name, rule, r in side:
            cells = []
            for m in SIDE_METRICS:
                z = r[m]["z"]
                cells.append(
                    f"{r[m]['difference']:+.4f} ({'—' if z is None else format(z, '+.1f')})"
                )
            lines.append(
                f"| `default-r256-{name.replace('_', '-')}` | {rule} | {' | '.join(cells)} |"
            )
    return "\n".join(lines)


def figure(res: dict[str, Any], path: Path) -> Path:
    """Each probe's F1 minus the three seeds' mean (the headline ``cv_floor`` where the
    probe ran all folds, else each fold's own floor, hollow) with two standard errors over
    trainings, sorted; the band is one training's spread (the seeds' ``cv_floor``), the
    dashed line the gain that would reach :data:`TARGET_F1`. Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    for name, by_rule in res["probes"].items():
        rule = "cv_floor" if "cv_floor" in by_rule else "fold"
        r = by_rule[rule]
        f = r["folds"]
        where = "8 folds" if rule == "cv_floor" else f"folds {f[0]}-{f[-1]}, own floor"
        seeds = f", {len(r['probe_each'])} seeds" if len(r["probe_each"]) > 1 else ""
        rows.append((r["difference"], r["std_error"], rule, f"{name} ({where}{seeds})", r))
    if not rows:
        raise ValueError("no probe to draw")
    rows.sort(key=lambda x: x[0])
    full = [r for *_, rule, _, r in rows if rule == "cv_floor"]
    fig, ax = plt.subplots(figsize=(8, 0.28 * len(rows) + 1.6))
    if full:
        spread, base = full[0]["one_training_std"], full[0]["baseline"]
        ax.axvspan(
            -spread, spread, color="#dddddd", label="one training's spread over 8 folds (±1 std)"
        )
        ax.axvline(
            TARGET_F1 - base,
            color="#c0392b",
            ls="--",
            label=f"the gain F1 {TARGET_F1:.2f} needs (+{TARGET_F1 - base:.3f})",
        )
    ax.axvline(0, color="black", lw=0.8)
    for y, (d, se, rule, _, _) in enumerate(rows):
        filled = rule == "cv_floor"
        ax.errorbar(
            d,
            y,
            xerr=2 * se,
            fmt="o",
            color="#1f4e79",
            mfc="#1f4e79" if filled else "white",
            capsize=2,
        )
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([label for *_, label, _ in rows], fontsize=7)
    ax.set_xlabel("per-image F1 minus default-r256's three seeds (± 2 standard errors)")
    ax.set_title(
        "Every default-r256 probe against the seeds: filled, Otsu + out-of-fold floor; "
        "hollow, each fold's own floor",
        fontsize=8,
    )
    if full:  # the band and the target line are drawn only beside full CVs
        ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", default=str(ROOT / "results"), help="the CV results")
    ap.add_argument("--out", default=str(ROOT / "results" / "study_seeds.json"))
    ap.add_argument(
        "--figure", default=str(ROOT / "results" / "figures" / "study_seeds.png"), help="PNG"
    )
    args = ap.parse_args(argv)
    results = Path(args.results)
    reread()

    out: dict[str, dict[str, Any]] = {}
    for name in probes(results):
        by_rule = {r: x for r in RULES if (x := spread(results, name, r)) is not None}
        if by_rule:
            out[name] = by_rule
    res = {
        "combo": COMBO,
        "baseline": [d.replace("cv_", "").replace("_", "-") for d in SEEDS],
        "probe_seeds": {k: list(v) for k, v in PROBE_SEEDS.items()},
        "probes": out,
    }
    write_json(Path(args.out), res)
    print(json.dumps({k: v for k, v in res.items() if k != "probes"}, indent=1))
    print(markdown(res))
    print(f"wrote {args.out}")
    if out:
        print(f"wrote {figure(res, Path(args.figure))}")
    return res


if __name__ == "__main__":
    main()
