"""``glaredet serve`` under load, on loopback only: ``make bench``.

Starts ``glaredet serve`` (the default model, ``--slots`` requests at a time) as its own
process on 127.0.0.1 and, from threads of this one, in one run:

1. at capacity: as many clients as slots, each posting the built-in scene again and again
   for ``--seconds``: requests/s, p50 / p99 latency, and no 5xx but 503;
2. a burst of corrupt uploads: each answered 415, and the server still healthy after;
3. beyond capacity: four clients a slot for a third of ``--seconds``: the excess is 503s
   at once, never a timeout or a crash.

Every request loop is bounded in count and time. The server's resident memory is read
from /proc each second; the run reports its first, last and highest value. Writes
``results/bench_serve.json``. ``--screenshot PNG`` also takes the README's picture of the
page (headless Chromium).
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402
import httpx  # noqa: E402
import numpy as np  # noqa: E402

from glaredet.io import write_json  # noqa: E402
from glaredet.synthetic import example_scene  # noqa: E402

SCENE = cv2.imencode(".png", np.ascontiguousarray(example_scene()[0][..., ::-1]))[1].tobytes()
MAX_REQUESTS = 100_000  # a bound on every loop, whatever the rate


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def load(url: str, clients: int, seconds: float, body: bytes) -> dict[str, object]:
    """``clients`` threads posting ``body`` for ``seconds``: status counts, latencies."""
    codes: Counter[str] = Counter()
    latencies: list[float] = []
    lock = threading.Lock()
    stop = time.perf_counter() + seconds

    def client() -> None:
        with httpx.Client(timeout=30) as c:
            for _ in range(MAX_REQUESTS):
                if time.perf_counter() > stop:
                    return
                t0 = time.perf_counter()
                try:
                    code = str(c.post(url + "/v1/detect", content=body).status_code)
                except httpx.TimeoutException:
                    code = "timeout"
                except httpx.TransportError:
                    code = "connection error"
                with lock:
                    codes[code] += 1
                    if code == "200":
                        latencies.append((time.perf_counter() - t0) * 1000)

    threads = [threading.Thread(target=client) for _ in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    ok = sorted(latencies)
    return {
        "clients": clients,
        "seconds": seconds,
        "codes": dict(codes),
        "ok_per_s": round(len(ok) / seconds, 2),
        "p50_ms": round(statistics.median(ok), 1) if ok else None,
        "p99_ms": round(ok[min(len(ok) - 1, int(0.99 * len(ok)))], 1) if ok else None,
    }


def screenshot(url: str, out: str) -> None:
    import shutil
    import tempfile

    from playwright.sync_api import sync_playwright

    from tests.helpers import BROWSER_FLAGS

    with tempfile.TemporaryDirectory() as tmp, sync_playwright() as p:
        scene = Path(tmp) / "scene.png"
        scene.write_bytes(SCENE)
        exe = shutil.which("chromium")
        browser = p.chromium.launch(executable_path=exe, args=BROWSER_FLAGS)
        page = browser.new_page(viewport={"width": 1000, "height": 900})
        page.goto(url + "/")
        page.wait_for_selector("#model option", state="attached")
        page.set_input_files("#file", str(scene))
        page.wait_for_function("document.getElementById('overlay').naturalWidth > 0")
        page.screenshot(path=out)
        browser.close()
    print(f"wrote {out}", file=sys.stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--slots", type=int, default=2)
    ap.add_argument("--screenshot", default=None)
    ap.add_argument("--out", default=str(ROOT / "results" / "bench_serve.json"))
    a = ap.parse_args()
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    cmd = [sys.executable, "-m", "glaredet.cli", "serve", "--model", "default", "--port",
           str(port), "--slots", str(a.slots), "--threads", "1"]  # fmt: skip
    server = subprocess.Popen(cmd, stderr=subprocess.DEVNULL)
    memory: list[float] = []
    try:
        for _ in range(600):
            try:
                if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                time.sleep(0.1)
        watching = True

        def watch() -> None:
            while watching and server.poll() is None:
                memory.append(rss_mb(server.pid))
                time.sleep(1)

        watcher = threading.Thread(target=watch)
        watcher.start()
        at = load(url, a.slots, a.seconds, SCENE)
        with httpx.Client(timeout=30) as c:
            corrupt = Counter(
                str(c.post(url + "/v1/detect", content=b"\xff\xd8junk" * 20).status_code)
                for _ in range(100)
            )
            healthy = c.get(url + "/healthz").status_code == 200
        beyond = load(url, 4 * a.slots, a.seconds / 3, SCENE)
        if a.screenshot:
            screenshot(url, a.screenshot)
        watching = False
        watcher.join()
    finally:
        server.terminate()
        server.wait(30)
    res = {
        "model": "default", "slots": a.slots, "threads": 1, "at_capacity": at,
        "corrupt_burst": {"codes": dict(corrupt), "healthy_after": healthy}, "beyond": beyond,
        "server_rss_mb": {"first": round(memory[0], 1), "last": round(memory[-1], 1),
                          "max": round(max(memory), 1),
                          "after_10_s": {"first": round(memory[10], 1),
                                         "last": round(memory[-1], 1),
                                         "max": round(max(memory[10:]), 1)},
                          "each_second": [round(m, 1) for m in memory]},
    }  # fmt: skip
    for name in ("at_capacity", "beyond"):
        r = res[name]
        print(f"{name:12s} {r['clients']} client(s): {r['ok_per_s']} ok/s, p50 {r['p50_ms']} ms, "
              f"p99 {r['p99_ms']} ms, codes {r['codes']}")  # fmt: skip
    print(f"corrupt burst: {dict(corrupt)}, healthy after: {healthy}")
    mem = res["server_rss_mb"]
    print(f"server memory (MB): first {mem['first']}, last {mem['last']}, max {mem['max']}; "
          f"after its first 10 s: {mem['after_10_s']}")  # fmt: skip
    write_json(a.out, res)
    print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
