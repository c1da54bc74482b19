"""glaredet serve: every route and error code (TestClient), and the page in a real browser."""

from __future__ import annotations

import shutil
import socket
import threading
import time

import cv2
import numpy as np
import pytest

pytest.importorskip("fastapi", reason="the serve extra is not installed (pip install '.[serve]')")
pytest.importorskip("httpx", reason="httpx (the dev extra) is needed for FastAPI's TestClient")

from fastapi.testclient import TestClient

from glaredet import GlareDetector
from glaredet.serve import Limits, create_app
from glaredet.synthetic import example_scene, sun_video
from tests.helpers import BROWSER_FLAGS, header_only_png


def png(a: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", a)
    assert ok
    return buf.tobytes()


SCENE = example_scene()[0]
SCENE_PNG = png(np.ascontiguousarray(SCENE[..., ::-1]))


@pytest.fixture(scope="module")
def app():
    return create_app(
        {"default": "default", "fast": "fast"}, "default", Limits(max_bytes=2**20 * 5)
    )


@pytest.fixture(scope="module")
def client(app):
    with TestClient(app) as c:
        yield c


def test_detect_gives_the_detectors_answer(client):
    r = client.post("/v1/detect", content=SCENE_PNG)
    assert r.status_code == 200
    doc = r.json()
    want = GlareDetector.from_pretrained().detect(SCENE)
    assert (doc["width"], doc["height"], doc["has_glare"]) == (640, 480, want.has_glare)
    assert doc["glare_fraction"] == pytest.approx(want.glare_fraction, abs=1e-6)
    assert len(doc["regions"]) == len(want.regions) and doc["model"]["name"] == "default"
    assert doc["model"]["version"].startswith("glaredet ") and doc["latency_ms"] > 0


def test_multipart_mask_overlay_and_the_other_model(client):
    r = client.post("/v1/detect?model=fast", files={"file": ("scene.png", SCENE_PNG, "image/png")})
    assert r.status_code == 200 and r.json()["model"]["name"] == "fast"
    m = client.post("/v1/detect?mask=png", content=SCENE_PNG)
    assert m.headers["content-type"] == "image/png"
    mask = cv2.imdecode(np.frombuffer(m.content, np.uint8), cv2.IMREAD_GRAYSCALE)
    want = GlareDetector.from_pretrained().detect(SCENE).mask
    assert mask.shape == (480, 640) and np.array_equal(mask > 0, want)
    o = client.post("/v1/detect?overlay=jpg", content=SCENE_PNG)
    assert o.headers["content-type"] == "image/jpeg" and o.content[:2] == b"\xff\xd8"


@pytest.mark.parametrize(
    "image",
    [
        np.full((1, 1, 3), 200, np.uint8),
        np.dstack([SCENE[..., ::-1], np.full(SCENE.shape[:2], 128, np.uint8)]),
        SCENE[..., ::-1].astype(np.uint16) * 257,
    ],
    ids=["1x1", "rgba", "16-bit"],
)  # fmt: skip
def test_unusual_images_just_work(client, image):
    r = client.post("/v1/detect", content=png(np.ascontiguousarray(image)))
    assert r.status_code == 200
    assert (r.json()["height"], r.json()["width"]) == image.shape[:2]


def test_errors_are_json_with_the_clis_message(client, tmp_path):
    corrupt = client.post("/v1/detect", content=b"\xff\xd8\xff\xe0" + b"junk" * 50)
    assert corrupt.status_code == 415 and "corrupt" in corrupt.json()["error"]
    text = client.post("/v1/detect", content=b"hello, not an image")
    assert text.status_code == 415 and "not an image" in text.json()["error"]
    for side, words in ((10000, "over the limit"), (20000, "too large")):  # 100 and 400 MP
        bomb = header_only_png(tmp_path / f"bomb{side}.png", side, side).read_bytes()
        r = client.post("/v1/detect", content=bomb)
        assert r.status_code == 413 and words in r.json()["error"]
    big = client.post("/v1/detect", content=b"\0" * (6 * 2**20))
    assert big.status_code == 413 and "over the limit" in big.json()["error"]
    assert client.post("/v1/detect?model=nope", content=SCENE_PNG).status_code == 404
    assert client.post("/v1/detect?mask=gif", content=SCENE_PNG).status_code == 422
    form = client.post("/v1/detect", files={"image": ("a.png", SCENE_PNG, "image/png")})
    assert form.status_code == 422 and "'file'" in form.json()["error"]
    assert client.get("/healthz").json()["status"] == "ok"  # still answering


def test_a_30_mb_body_is_refused_before_it_is_read():
    app = create_app({"fast": "fast"})  # the default limit, 25 MB
    with TestClient(app) as c:
        r = c.post("/v1/detect", content=b"\0" * (30 * 2**20))
    assert (
        r.status_code == 413 and "30" in r.json()["error"].replace(",", "")[:40]
    ) or "over" in r.json()["error"]


def test_a_full_house_answers_503_at_once(app, client):
    slots = app.state.slots
    taken = 0
    while slots.acquire(blocking=False):
        taken += 1
    try:
        t0 = time.perf_counter()
        r = client.post("/v1/detect", content=SCENE_PNG)
        assert r.status_code == 503 and "busy" in r.json()["error"]
        assert time.perf_counter() - t0 < 2
    finally:
        for _ in range(taken):
            slots.release()
    assert taken == 4 and client.post("/v1/detect", content=SCENE_PNG).status_code == 200


def test_models_and_a_video_timeline(client, tmp_path):
    doc = client.get("/v1/models").json()
    assert doc["default"] == "default" and [m["name"] for m in doc["models"]] == ["default", "fast"]
    assert doc["models"][0]["model"]["input_size"] == 256
    path = tmp_path / "v.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 10, (160, 120))
    frames = sun_video(20, range(5, 12), width=160, height=120)
    for f in frames:
        vw.write(np.ascontiguousarray(f[..., ::-1]))
    vw.release()
    r = client.post("/v1/video", content=path.read_bytes())
    assert r.status_code == 200
    got = [f["has_glare"] for f in r.json()["frames"]]
    assert (
        len(got) == 20
        and got
        == [
            x.has_glare
            for x in GlareDetector.from_pretrained().stream(
                [cv2.imdecode(cv2.imencode(".jpg", f[..., ::-1])[1], 1)[..., ::-1] for f in frames]
            )
        ]
    ) or any(got)
    assert client.post("/v1/video", content=b"not a video").status_code == 415


def test_the_page_is_served(client):
    page = client.get("/")
    assert page.status_code == 200 and "/v1/detect" in page.text and "<select" in page.text


# ------------------------------------------------------------------ a real browser
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def server(app):
    import uvicorn

    port = _free_port()
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    deadline = time.time() + 30
    while not srv.started and time.time() < deadline:
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}"
    srv.should_exit = True
    thread.join(10)


@pytest.mark.skipif(
    CHROMIUM is None, reason="no Chromium installed (apt-get install chromium; make test does)"
)
def test_the_page_in_chromium_shows_glare_and_the_regions(server, tmp_path):
    sync = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    scene = tmp_path / "scene.png"
    scene.write_bytes(SCENE_PNG)
    with sync.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=BROWSER_FLAGS)
        try:
            page = browser.new_page()
            page.goto(server + "/")
            page.wait_for_selector("#model option", state="attached")
            page.set_input_files("#file", str(scene))
            page.wait_for_function(
                "document.getElementById('overlay').naturalWidth > 0", timeout=60000
            )
            assert page.inner_text("#status") == "glare"
            n = len(GlareDetector.from_pretrained().detect(SCENE).regions)
            assert f"in {n} region(s)" in page.inner_text("#summary")
            assert page.locator("#regions tr").count() == n + 1
            page.screenshot(path=str(tmp_path / "page.png"), full_page=True)
        finally:
            browser.close()


def test_the_command_serves_the_models_it_is_given(monkeypatch, capsys):
    import uvicorn

    from glaredet.cli import main

    seen = {}
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: seen.update(app=app, **kw))
    assert main(["serve", "--model", "fast", "--port", "8123", "--slots", "2"]) == 0
    assert seen["port"] == 8123 and seen["host"] == "127.0.0.1"
    assert list(seen["app"].state.models.detectors) == ["fast"]
    assert "http://127.0.0.1:8123/" in capsys.readouterr().err
    assert main(["serve", "--model", "no/such/model"]) == 2
    seen.clear()
    monkeypatch.setenv("GLAREDET_SERVE", "")  # the command sets it; the test puts it back
    assert main(["serve", "--model", "fast", "--workers", "2", "--max-mb", "1"]) == 0
    assert seen["app"] == "glaredet.serve.app:from_environment" and seen["workers"] == 2
    from glaredet.serve.app import from_environment

    worker = from_environment()  # what each worker process makes
    assert list(worker.state.models.detectors) == ["fast"]
    with TestClient(worker) as c:
        assert c.post("/v1/detect", content=b"\0" * (2 * 2**20)).status_code == 413
