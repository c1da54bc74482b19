"""Is a held-out model's false-alarm rate in its network or in its checks? The same model
scored with its own decision and with another model's hand-set checks.

A fine-tuned or newly trained model keeps the checks its training tuned (the floor) or
left at the training defaults (white clipping read on max(R, G, B) at 250, no surround
check, no growth), while the shipped default's were chosen by its CV (white on
min(R, G, B) at 245, a surround level, growth). This study scores each ``--model`` on
``--source`` of a manifest twice, with the checks alone (frame scores set aside): as it
is, and with the checks of ``--gate-from`` (every decision field but the model's floor
``p_min``). The models should not have trained on the source (a
``glaredet eval --leave-source-out`` work folder's ``without-<source>``).

Run: ``python -m lab.studies.gate --manifest data/shared.toml --gate-from default
--model runs/lso-then-mixed-b50/without-glare-free --source glare-free``
(about a minute per model and source); ``--set max_surround=256`` changes one field of
the lent checks. Writes ``results/study_gate.json``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

from glaredet.cli.common import model_location
from glaredet.decision import DecisionConfig, with_frame_rule
from glaredet.detector import GlareDetector
from glaredet.evaluate import evaluate_source
from glaredet.io import write_json
from glaredet.sources.manifest import read_manifest, usable_source

ROOT = Path(__file__).resolve().parents[2]


def gated(own: DecisionConfig, gate: DecisionConfig) -> DecisionConfig:
    """``gate``'s checks with ``own``'s floor, frame score set aside."""
    return with_frame_rule(replace(gate, p_min=own.p_min), "checks")


def with_changes(gate: DecisionConfig, changes: list[str]) -> DecisionConfig:
    """``gate`` with each ``FIELD=VALUE`` of ``changes`` set (the value read as the
    field's type: a number, or text such as ``min``)."""
    out = gate
    for change in changes:
        field, sep, value = change.partition("=")
        if not sep or not hasattr(gate, field):
            raise SystemExit(f"--set {change!r}: expected FIELD=VALUE of a decision field")
        kind = type(getattr(gate, field))
        out = replace(out, **{field: kind(value)})
    return out


def accuracy(det: GlareDetector, report: Any) -> dict[str, Any]:
    """Frames decided right, false alarms and recall of one source."""
    row = evaluate_source(det, report)
    doc = row.to_json()
    return {k: doc.get(k) for k in ("frames", "recall", "false_alarms", "accuracy")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--manifest", default=str(ROOT / "data" / "shared.toml"))
    ap.add_argument("--gate-from", default="default", help="the model whose checks are lent")
    ap.add_argument("--model", action="append", required=True, help="a model folder (repeat)")
    ap.add_argument("--source", action="append", required=True, help="its source (repeat)")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="change one field of the lent checks, e.g. max_surround=256 (repeat)",
    )
    ap.add_argument("--out", default=str(ROOT / "results" / "study_gate.json"))
    args = ap.parse_args(argv)
    if len(args.model) != len(args.source):
        raise SystemExit("give one --source per --model")
    specs = {s.name: s for s in read_manifest(args.manifest)}
    gate = with_changes(GlareDetector.load(model_location(args.gate_from)).decision, args.set)
    rows = []
    for model, source in zip(args.model, args.source, strict=True):
        report = usable_source(specs[source], args.manifest)
        det = GlareDetector.load(model_location(model))
        own = det.decision
        row: dict[str, Any] = {"model": model, "source": source}
        det.decision = with_frame_rule(own, "checks")
        row["own_checks"] = accuracy(det, report)
        det.decision = gated(own, gate)
        row[f"checks_of_{args.gate_from}"] = accuracy(det, report)
        rows.append(row)
        print(row, flush=True)
    write_json(Path(args.out), {"gate_from": args.gate_from, "changes": args.set, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
