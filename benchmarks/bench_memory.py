"""Peak memory per input pixel of ``glaredet detect``, and the pixel limit's refusal.

Each measurement is one fresh process running ``glaredet detect IMAGE --out DIR`` (the
shipped ``default``, onnxruntime when installed) that reports its own peak resident set
(``VmHWM``, Linux). The baseline is the same command on a 64x64 image (the interpreter,
the libraries and the model); what an image adds over it, divided by its pixels, is the
bytes per input pixel: about 3 for the decoded array, 4 while Pillow decodes, 4 for the
probabilities at the input's size and 1-2 for the mask and its checks. Target: <= 12.
The last row is a PNG whose header claims 14000x14000 (196 MP, 57 bytes): refused by the
100 MP limit from its header, so it must add almost nothing.

Run: ``python benchmarks/bench_memory.py [--sizes 1,10,50,100]``; writes
``results/bench_memory.json``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from glaredet.io import write_json
from tests.helpers import header_only_png

# the child reports VmHWM (its own peak; ru_maxrss would count the parent's memory at
# the fork, which exec does not reset)
CHILD = (
    "import sys\n"
    "from glaredet.cli import main\n"
    "code = main(sys.argv[1:])\n"
    "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0]\n"
    "print('PEAK', hwm.split()[1])\n"
    "raise SystemExit(code)\n"
)


def _peak_kib(image: Path, out: Path) -> tuple[int, int]:
    """``(peak RSS in KiB, exit code)`` of one detect run in a fresh process."""
    r = subprocess.run(
        [sys.executable, "-c", CHILD, "detect", str(image), "--out", str(out), "--force"],
        capture_output=True,
        text=True,
    )
    peak = [int(x.split()[1]) for x in r.stdout.splitlines() if x.startswith("PEAK")]
    return peak[0], r.returncode


def _scene(megapixels: float, path: Path) -> int:
    """A 4:3 frame of ``megapixels`` MP: dark, a bright disk (glare) in one corner."""
    h = round((megapixels * 1e6 * 3 / 4) ** 0.5)
    w = round(megapixels * 1e6 / h)
    a = np.full((h, w, 3), 40, np.uint8)
    cv2.circle(a, (w // 5, h // 5), max(2, h // 12), (255, 255, 255), -1)
    cv2.imwrite(str(path), a, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    return h * w


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1,10,50,100", help="megapixels, comma-separated")
    ap.add_argument("--out", default="results/bench_memory.json")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        _scene(64 * 64 / 1e6, t / "base.png")
        base, _ = _peak_kib(t / "base.png", t / "o")
        print(f"baseline (64x64): {base / 1024:.0f} MiB")
        for mp in [float(x) for x in args.sizes.split(",")]:
            pixels = _scene(mp, t / "in.png")
            peak, code = _peak_kib(t / "in.png", t / "o")
            per = (peak - base) * 1024 / pixels
            rows.append({"megapixels": mp, "peak_mib": round(peak / 1024, 1),
                         "bytes_per_pixel": round(per, 2), "exit": code})  # fmt: skip
            print(f"{mp:6.1f} MP: peak {peak / 1024:6.0f} MiB, {per:5.2f} bytes/pixel, exit {code}")
            (t / "in.png").unlink()
        header_only_png(t / "bomb.png", 14000, 14000)
        peak, code = _peak_kib(t / "bomb.png", t / "o")
        extra = (peak - base) / 1024
        print(f"196 MP header, refused: peak {peak / 1024:.0f} MiB (+{extra:.0f} MiB), exit {code}")
    doc = {
        "baseline_mib": round(base / 1024, 1),
        "rows": rows,
        "refused_196mp": {"extra_mib": round(extra, 1), "exit": code},
        "target_bytes_per_pixel": 12,
    }
    write_json(args.out, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
