"""Speed of the four representations on a 1920x1080 frame, one thread.

Prints the median time of each representation and of all four, and the exact contrast
map against (a) the float64 reference loop of the tests (timed on a crop and scaled per
pixel) and (b) the paper's stride-4 approximation. Run: ``make bench``.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import cv2

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from glaredet import representations as reps  # noqa: E402
from glaredet.io import write_json  # noqa: E402
from glaredet.synthetic import example_scene  # noqa: E402
from tests.reference import ref_contrast_raw  # noqa: E402


def median_time(fn, repeats: int = 7) -> float:
    fn()  # warm up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> dict:
    cv2.setNumThreads(1)
    frame, _ = example_scene(1920, 1080, seed=0)
    rows = {}
    for name in reps.NAMES:
        rows[name] = median_time(lambda n=name: reps.compute(frame, [n]))
    rows["all four"] = median_time(lambda: reps.compute(frame, reps.NAMES))
    stride4 = median_time(lambda: reps.contrast(frame, stride=4))
    crop = frame[500:532, 900:932]
    t0 = time.perf_counter()
    ref_contrast_raw(crop)
    ref_crop = time.perf_counter() - t0
    ref_full = ref_crop * (frame.shape[0] * frame.shape[1]) / (crop.shape[0] * crop.shape[1])
    exact = rows["contrast"]
    print("representations on a 1920x1080 frame, 1 thread (median of 7)")
    for k, v in rows.items():
        print(f"  {k:<12} {v * 1000:8.1f} ms")
    print(f"  contrast stride=4 {stride4 * 1000:8.1f} ms")
    print(f"  reference loop (scaled from a 32x32 crop) {ref_full:8.1f} s")
    print(f"exact contrast vs reference loop: {ref_full / exact:,.0f}x faster")
    print(f"exact contrast vs stride-4 mode:  {stride4 / exact:.2f}x (stride-4 time / exact time)")
    result = {
        "frame": [1920, 1080],
        "threads": 1,
        "median_s": rows,
        "contrast_stride4_s": stride4,
        "reference_loop_s_scaled": ref_full,
        "speedup_exact_vs_reference": ref_full / exact,
        "ratio_stride4_vs_exact": stride4 / exact,
    }
    return result


if __name__ == "__main__":
    res = main()
    out = ROOT / "results" / "bench_representations.json"
    write_json(out, res)
    print(f"wrote {out.relative_to(ROOT)}")
