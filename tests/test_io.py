from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from glaredet.errors import GlareDetError, ImageReadError, InvalidImageError
from glaredet.io import atomic_open, read_image, to_rgb8, write_image, write_json


def _save(path, arr, mode=None, **kw):
    Image.fromarray(arr, mode=mode).save(path, **kw) if mode else Image.fromarray(arr).save(
        path, **kw
    )
    return path


def test_rgb_png_round_trip(tmp_path):
    arr = np.random.default_rng(0).integers(0, 256, (7, 5, 3), dtype=np.uint8)
    write_image(tmp_path / "a.png", arr)
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), arr)


def test_grayscale_becomes_three_channels(tmp_path):
    g = np.arange(20, dtype=np.uint8).reshape(4, 5)
    out = read_image(_save(tmp_path / "g.png", g))
    assert out.shape == (4, 5, 3)
    np.testing.assert_array_equal(out[..., 1], g)


def test_rgba_is_composited_over_black(tmp_path):
    a = np.zeros((2, 2, 4), np.uint8)
    a[..., :3] = 255
    a[0, 0, 3] = 255  # one opaque white pixel, the rest transparent white
    out = read_image(_save(tmp_path / "a.png", a))
    assert out[0, 0].tolist() == [255, 255, 255]
    assert out[1, 1].tolist() == [0, 0, 0]


def test_16bit_grayscale(tmp_path):
    g = np.array([[0, 65535], [257 * 100, 257 * 200]], np.uint16)
    Image.fromarray(g).save(tmp_path / "g16.png")
    out = read_image(tmp_path / "g16.png")
    assert out[:, :, 0].tolist() == [[0, 255], [100, 200]]


def test_16bit_rgb_via_opencv(tmp_path):
    import cv2

    arr = np.zeros((3, 4, 3), np.uint16)
    arr[..., 2] = 65535  # red in BGR order
    cv2.imwrite(str(tmp_path / "rgb16.png"), arr)
    out = read_image(tmp_path / "rgb16.png")
    assert out.shape == (3, 4, 3) and out[0, 0].tolist() == [255, 0, 0]


def test_palette_image(tmp_path):
    im = Image.new("P", (3, 2))
    im.putpalette([255, 0, 0, 0, 255, 0] + [0] * 762)
    im.putpixel((1, 0), 1)
    im.save(tmp_path / "p.png")
    out = read_image(tmp_path / "p.png")
    assert out[0, 0].tolist() == [255, 0, 0] and out[0, 1].tolist() == [0, 255, 0]


def test_exif_orientation_is_applied(tmp_path):
    arr = np.zeros((2, 4, 3), np.uint8)  # wide
    im = Image.fromarray(arr)
    exif = im.getexif()
    exif[0x0112] = 6  # rotate 90 degrees for display
    im.save(tmp_path / "o.jpg", exif=exif)
    assert read_image(tmp_path / "o.jpg").shape == (4, 2, 3)


def test_non_ascii_path(tmp_path):
    d = tmp_path / "Blendung_日本"
    d.mkdir()
    arr = np.full((3, 3, 3), 9, np.uint8)
    write_image(d / "bild é.png", arr)
    np.testing.assert_array_equal(read_image(d / "bild é.png"), arr)


def test_one_pixel_image(tmp_path):
    out = read_image(_save(tmp_path / "one.png", np.full((1, 1, 3), 7, np.uint8)))
    assert out.shape == (1, 1, 3)


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda p: p.write_bytes(b""), "empty"),
        (lambda p: p.write_text("hello, not an image"), "not an image"),
        (lambda p: p.write_bytes(b"\xff\xd8\xff\xe0" + b"\x00" * 10 + b"garbage" * 20), "image"),
        (lambda p: p.mkdir(), "directory"),
        (lambda p: None, "no such file"),
    ],
    ids=["empty", "text", "corrupt-jpeg", "directory", "missing"],
)
def test_bad_files_raise_typed_error_naming_the_file(tmp_path, make, words):
    p = tmp_path / "bad.jpg"
    make(p)
    with pytest.raises(ImageReadError) as exc:
        read_image(p)
    assert "bad.jpg" in str(exc.value) and words in str(exc.value)
    assert isinstance(exc.value, GlareDetError) and isinstance(exc.value, OSError)


def test_truncated_jpeg_raises(tmp_path):
    arr = np.random.default_rng(0).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    Image.fromarray(arr).save(tmp_path / "full.jpg", quality=90)
    data = (tmp_path / "full.jpg").read_bytes()
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) // 2])
    with pytest.raises(ImageReadError, match=r"cut\.jpg"):
        read_image(tmp_path / "cut.jpg")


def test_to_rgb8_conversions():
    assert to_rgb8(np.ones((2, 2), bool))[0, 0].tolist() == [255] * 3
    assert to_rgb8(np.full((2, 2, 3), 0.5, np.float32))[0, 0, 0] == 128
    assert to_rgb8(np.full((2, 2, 1), 200.0))[0, 0, 0] == 200
    with pytest.raises(InvalidImageError):
        to_rgb8(np.zeros((2, 2, 2), np.uint8))
    with pytest.raises(InvalidImageError):
        to_rgb8(np.zeros((0, 3), np.uint8))


def test_atomic_open_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.txt"
    with pytest.raises(RuntimeError), atomic_open(target, "w") as fh:
        fh.write("partial")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_atomic_open_refuses_a_directory_and_leaves_it_as_it_was(tmp_path):
    from glaredet.errors import OutputPathError

    (tmp_path / "d").mkdir()
    with pytest.raises(OutputPathError, match="is a directory"), atomic_open(tmp_path / "d"):
        pass
    assert list(tmp_path.iterdir()) == [tmp_path / "d"]
    assert list((tmp_path / "d").iterdir()) == []


def test_bilevel_image(tmp_path):
    im = Image.new("1", (3, 2))
    im.putpixel((2, 1), 1)
    im.save(tmp_path / "b.png")
    out = read_image(tmp_path / "b.png")
    assert out.shape == (2, 3, 3)
    assert out[1, 2].tolist() == [255] * 3 and out[0, 0].tolist() == [0] * 3


def test_grayscale_with_alpha_is_composited_over_black(tmp_path):
    la = np.zeros((2, 2, 2), np.uint8)
    la[..., 0] = 200
    la[0, 0, 1] = 255  # opaque; the others transparent
    Image.fromarray(la, mode="LA").save(tmp_path / "la.png")
    out = read_image(tmp_path / "la.png")
    assert out[0, 0].tolist() == [200] * 3 and out[1, 1].tolist() == [0] * 3


def test_cmyk_jpeg_becomes_rgb(tmp_path):
    Image.new("CMYK", (4, 4), (0, 0, 0, 0)).save(tmp_path / "c.jpg", quality=95)
    out = read_image(tmp_path / "c.jpg")
    assert out.shape == (4, 4, 3) and out.min() >= 250  # no ink: white


def test_32bit_integer_and_float_tiffs(tmp_path):
    i32 = np.array([[0, 65535], [257 * 10, 257 * 250]], np.int32)
    Image.fromarray(i32, mode="I").save(tmp_path / "i.tif")
    assert read_image(tmp_path / "i.tif")[..., 0].tolist() == [[0, 255], [10, 250]]
    f = np.array([[0.0, 1.0], [0.5, 0.25]], np.float32)
    Image.fromarray(f, mode="F").save(tmp_path / "f.tif")
    assert read_image(tmp_path / "f.tif")[..., 0].tolist() == [[0, 255], [128, 64]]


def test_format_only_opencv_reads_falls_back_to_it(tmp_path):
    import cv2

    bgr = np.zeros((3, 5, 3), np.float32)
    bgr[..., 2] = 1.0  # red, in OpenCV's BGR order
    p = tmp_path / "r.hdr"  # Radiance HDR: OpenCV reads it, Pillow does not
    assert cv2.imwrite(str(p), bgr)
    out = read_image(p)
    assert out.shape == (3, 5, 3) and out[0, 0].tolist() == [255, 0, 0]


@pytest.mark.parametrize("bits", [10, 12, 14])
def test_right_aligned_camera_bit_depths_in_16bit_files(tmp_path, bits):
    top = 2**bits - 1
    g = np.array([[0, top], [top // 2, top // 4]], np.uint16)
    Image.fromarray(g).save(tmp_path / "g.png")
    out = read_image(tmp_path / "g.png")[..., 0]
    assert out[0].tolist() == [0, 255]  # clipped highlights stay clipped
    assert abs(int(out[1, 0]) - 128) <= 1 and abs(int(out[1, 1]) - 64) <= 1


def test_bit_depth_follows_the_maximum():
    # a 16-bit maximum keeps the 16-bit scale; 8-bit data in a wide integer stays 8-bit
    assert to_rgb8(np.array([[65535, 4095]], np.uint16))[0, :, 0].tolist() == [255, 16]
    assert to_rgb8(np.array([[255, 128]], np.int32))[0, :, 0].tolist() == [255, 128]
    assert to_rgb8(np.array([[256, 1023]], np.uint16))[0, :, 0].tolist() == [64, 255]


def test_write_json_is_atomic_and_keeps_the_old_file_on_failure(tmp_path):
    p = tmp_path / "sub" / "r.json"
    doc = {"f1": 0.5, "ids": ["try_001"], "nested": {"a": [1, 2]}}
    write_json(p, doc)
    assert p.read_text() == json.dumps(doc, indent=1) + "\n"
    with pytest.raises(TypeError):
        write_json(p, {"bad": object()})  # not serializable, fails half-way
    assert p.read_text() == json.dumps(doc, indent=1) + "\n"
    assert [q.name for q in p.parent.iterdir()] == ["r.json"]  # no temporary file left
