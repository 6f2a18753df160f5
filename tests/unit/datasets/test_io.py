import numpy as np
import pytest

from ffframework.datasets import io as dio


def test_png_header_and_jpeg_size(tmp_path):
    dio.write_image(tmp_path / "d.png", np.zeros((7, 11), np.uint16))
    dio.write_image(tmp_path / "c.png", np.zeros((5, 9, 3), np.uint8))
    dio.write_image(tmp_path / "c.jpg", np.full((6, 10, 3), 128, np.uint8))
    assert dio.png_header(tmp_path / "d.png") == (11, 7, 16, "grey")
    assert dio.png_header(tmp_path / "c.png") == (9, 5, 8, "RGB")
    assert dio.png_header(tmp_path / "c.jpg") is None
    assert dio.image_size(tmp_path / "c.jpg") == (10, 6)
    with pytest.raises(FileNotFoundError, match="missing file"):
        dio.png_header(tmp_path / "nope.png")


def test_read_colour_converts_grey_and_scales(tmp_path):
    dio.write_image(tmp_path / "g.png", np.full((4, 5), 255, np.uint8))
    rgb = dio.read_colour(tmp_path / "g.png")
    assert rgb.shape == (4, 5, 3) and rgb.dtype == np.float32 and np.allclose(rgb, 1.0)


def test_read_depth_rejects_8_bit(tmp_path):
    dio.write_image(tmp_path / "d8.png", np.full((4, 5), 9, np.uint8))
    with pytest.raises(ValueError, match="16-bit"):
        dio.read_depth_raw(tmp_path / "d8.png")


def test_unreadable_image_names_the_file(tmp_path):
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"not a png at all")
    with pytest.raises(ValueError, match="broken.png"):
        dio.read_colour(bad)


def test_decoders_invalid_values_and_truncation():
    raw = np.array([[0, 1000, 65535, 4000]], np.uint16)
    m = dio.decode_depth(raw, "scale", 1000.0, invalid=(65535,), trunc=3.0)
    assert m.tolist() == [[0.0, 1.0, 0.0, 0.0]]
    m = dio.decode_depth(raw, "scale", 1000.0, minimum=1.5)
    assert m[0, 1] == 0.0 and m[0, 3] == pytest.approx(4.0)
    lf = dio.decode_depth(np.array([[8 * 5000 + 7, 7]], np.uint16), "labelfusion", 1.0)
    assert (
        lf[0, 0] == pytest.approx(0.5) and lf[0, 1] == 0.0
    )  # (v >> 3) / 1e4; low bits carry no depth
    with pytest.raises(KeyError, match="labelfusion"):
        dio.decode_depth(raw, "nope", 1.0)


def test_read_matrix_errors(tmp_path):
    (tmp_path / "short.txt").write_text("1 0 0\n0 1 0\n")
    with pytest.raises(ValueError, match="short.txt.*4x4"):
        dio.read_matrix(tmp_path / "short.txt")
    (tmp_path / "words.txt").write_text("a b c")
    with pytest.raises(ValueError, match="words.txt"):
        dio.read_matrix(tmp_path / "words.txt", (1, 3))
    m = np.arange(16.0).reshape(4, 4)
    (tmp_path / "m.txt").write_text(dio.format_matrix(m))
    assert np.array_equal(dio.read_matrix(tmp_path / "m.txt"), m)
