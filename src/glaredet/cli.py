"""The ``glaredet`` command: parse arguments, call the library, print.

Exit codes: 0 success, 1 a failure (bad input, bad model, no usable data), 2 usage error.
Every failure prints one line ``glaredet: error: ...`` on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from glaredet.errors import GlareDetError

__all__ = ["main"]


class _Usage(Exception):
    """A usage error found after parsing (exit 2)."""


def _err(msg: str) -> None:
    print(f"glaredet: error: {msg}", file=sys.stderr)


def _refuse_existing(paths: Sequence[Path], force: bool) -> None:
    if force:
        return
    existing = [p for p in paths if p.exists()]
    if existing:
        raise _Usage(f"{existing[0]} exists; pass --force to replace it")


# ---------------------------------------------------------------- data check
def _cmd_data_check(args: argparse.Namespace) -> int:
    from glaredet.dataset import check_dataset

    report = check_dataset(args.dir, progress=not args.json and sys.stderr.isatty())
    if args.json:
        print(json.dumps(report.to_json(), indent=1))
    else:
        print(report.to_text())
    if not report.usable:
        _err(f"{args.dir}: no usable image/mask pair; see the problems above")
        return 1
    return 0


def _cmd_data_folds(args: argparse.Namespace) -> int:
    from glaredet.dataset import check_dataset, make_folds, save_folds

    report = check_dataset(args.dir)
    if not report.usable:
        _err(f"{args.dir}: no usable image/mask pair")
        return 1
    folds = make_folds(report.usable, k=args.k, seed=args.seed)
    save_folds(args.out, folds, seed=args.seed, dataset=args.dataset_name, pairs=len(report.usable))
    print(f"wrote {args.out}: {args.k} folds over {len(report.usable)} pairs (seed {args.seed})")
    return 0


# ---------------------------------------------------------------- represent
def _cmd_represent(args: argparse.Namespace) -> int:
    from glaredet.io import read_image, write_image
    from glaredet.visualize import representation_images, representation_panel

    image = read_image(args.image)
    out = Path(args.out)
    stem = Path(args.image).stem
    names = ["rgb", "hsv", "contrast", "photometric", "panel"]
    targets = {n: out / f"{stem}_{n}.png" for n in names}
    _refuse_existing(list(targets.values()), args.force)
    ims = representation_images(image, window=args.window, stride=args.stride)
    ims["panel"] = representation_panel(image, window=args.window)
    for n in names:
        write_image(targets[n], ims[n])
    print(f"wrote {len(names)} images to {out}/ ({stem}_panel.png shows all four side by side)")
    return 0


# ---------------------------------------------------------------- demo
def _cmd_demo(args: argparse.Namespace) -> int:
    from glaredet.io import read_image, write_image
    from glaredet.synthetic import example_scene
    from glaredet.visualize import representation_panel

    out = Path(args.out)
    if args.image:
        image = read_image(args.image)
        stem = Path(args.image).stem
    else:
        image, _ = example_scene()
        stem = "example"
        write_image(out / f"{stem}.png", image)
    write_image(out / f"{stem}_panel.png", representation_panel(image))
    print(
        f"{stem}: {image.shape[1]}x{image.shape[0]}; representations panel: "
        f"{out / (stem + '_panel.png')}"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    from glaredet import __version__

    p = argparse.ArgumentParser(prog="glaredet", description="Find glare in camera images.")
    p.add_argument("--version", action="version", version=f"glaredet {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    data = sub.add_parser("data", help="inspect the released dataset")
    dsub = data.add_subparsers(dest="data_command", required=True)
    chk = dsub.add_parser("check", help="report pairs, problems, sizes, glare fractions")
    chk.add_argument("dir", help="dataset folder (the clone of maesfahani/glaredetection)")
    chk.add_argument("--json", action="store_true", help="print the report as JSON")
    chk.set_defaults(func=_cmd_data_check)
    fo = dsub.add_parser("folds", help="write k seeded folds over the usable pairs")
    fo.add_argument("dir")
    fo.add_argument("--k", type=int, default=8)
    fo.add_argument("--seed", type=int, default=0)
    fo.add_argument("--dataset-name", default="maesfahani/glaredetection@27d26f9")
    fo.add_argument("--out", default="results/folds.json")
    fo.set_defaults(func=_cmd_data_folds)

    rep = sub.add_parser("represent", help="write the four representations and a panel")
    rep.add_argument("image")
    rep.add_argument("--out", required=True, help="output folder")
    rep.add_argument("--window", type=int, default=17, help="contrast window (odd)")
    rep.add_argument("--stride", type=int, default=1, help="contrast stride (1 = exact)")
    rep.add_argument("--force", action="store_true", help="replace existing outputs")
    rep.set_defaults(func=_cmd_represent)

    demo = sub.add_parser("demo", help="run on the built-in example scene (or --image)")
    demo.add_argument("--image", default=None)
    demo.add_argument("--out", default="demo_out")
    demo.set_defaults(func=_cmd_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (also used as the console script)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except _Usage as exc:
        _err(str(exc))
        return 2
    except (GlareDetError, ValueError) as exc:
        _err(str(exc))
        return 1
    except OSError as exc:
        _err(f"{exc.filename or ''}: {exc.strerror or exc}".lstrip(": "))
        return 1
    except KeyboardInterrupt:
        _err("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
