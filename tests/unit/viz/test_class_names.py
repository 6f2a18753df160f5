"""Class names: any Unicode name works everywhere; control characters are refused at the click."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ffframework.datasets.clicks import Click, class_name_problem, load_clicks, save_clicks
from ffframework.labels.clicks import check_click
from ffframework.viz.mesh import LabelledGeometry
from ffframework.viz.ply import decode_class_comment, encode_class_comment, read_ply, write_ply

GOOD = ["mug", "Stuhl-ä", "椅子", "tasse à café", "a  b", '"quoted"', "back\\slash", "emoji 🪑"]
BAD = ["line\nbreak", "cr\rx", "nul\x00", "tab\tx", "del\x7f", "c1\x85", "ls\u2028", "rtl\u202eab"]


@pytest.mark.parametrize("name", GOOD)
def test_unicode_names_are_accepted(name):
    assert class_name_problem(name) is None
    assert class_name_problem(f"  {name} ") is None  # outer spaces are stripped elsewhere


@pytest.mark.parametrize("name", BAD)
def test_control_characters_are_refused(name):
    problem = class_name_problem(name)
    assert problem is not None and "control character U+" in problem
    click = Click(0, 1.0, 1.0, name)
    errors = [p for p in check_click(click) if p.level == "error"]
    assert len(errors) == 1 and "control character" in errors[0].message


def test_other_problems():
    assert "empty" in class_name_problem("  ")
    assert "at most 64" in class_name_problem("x" * 65)
    assert "must be a string" in class_name_problem(3)
    assert "U+D800" in class_name_problem("lone\ud800")


def test_click_files_keep_unicode_and_refuse_control_characters(tmp_path):
    path = save_clicks(tmp_path / "c.json", [Click(0, 1.0, 2.0, n) for n in GOOD])
    assert [c.cls for c in load_clicks(path)] == GOOD
    yaml_path = save_clicks(tmp_path / "c.yaml", [Click(0, 1.0, 2.0, "Stuhl-ä")])
    assert load_clicks(yaml_path)[0].cls == "Stuhl-ä"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"frame": 0, "u": 1, "v": 1, "class": "a\nb"}]), encoding="utf-8")
    with pytest.raises(ValueError, match=r"bad.json entry 0: .*control character U\+000A"):
        load_clicks(bad)
    latin1 = tmp_path / "latin1.json"
    latin1.write_bytes('[{"frame": 0, "u": 1, "v": 1, "class": "Stuhl-ä"}]'.encode("latin-1"))
    with pytest.raises(ValueError, match="latin1.json: a click file must be UTF-8 text"):
        load_clicks(latin1)


@pytest.mark.parametrize("name", [*GOOD, *BAD, "", " lead", "trail "])
def test_ply_comment_encoding_round_trips_any_name(name):
    text = encode_class_comment(name)
    assert text.isascii() and "\n" not in text and "\r" not in text
    assert decode_class_comment(text) == name


def test_ply_with_unicode_and_newline_names_keeps_its_header(tmp_path):
    names = ("Stuhl-ä", "line\nbreak", "椅子", '"q"', "mug", "end_header")
    verts = np.zeros((4, 3), np.float32)
    geom = LabelledGeometry(
        verts, np.zeros((4, 3), np.uint8), np.array([0, 1, 2, 5], np.int32), None, None, names
    )
    path = write_ply(tmp_path / "p.ply", geom)
    data = path.read_bytes()
    header = data[: data.index(b"end_header\n")]
    assert header.isascii()
    lines = header.decode().splitlines()
    assert sum(line.startswith("comment class") for line in lines) == len(names)
    assert 'comment class 0 "Stuhl-\\u00e4"' in lines and "comment class 4 mug" in lines
    back = read_ply(path)
    assert back.class_names == names and np.array_equal(back.labels, [0, 1, 2, 5])
    import open3d as o3d  # an independent reader still parses the file

    pc = o3d.t.io.read_point_cloud(str(path))
    assert np.array_equal(pc.point["label"].numpy().ravel(), [0, 1, 2, 5])


def test_plain_names_are_written_as_before(tmp_path):
    """Plain ASCII names stay readable as they were (files of earlier versions read the same)."""
    geom = LabelledGeometry(
        np.zeros((1, 3), np.float32),
        np.zeros((1, 3), np.uint8),
        np.zeros(1, np.int32),
        None,
        None,
        ("b c", "red_box"),
    )
    data = write_ply(tmp_path / "p.ply", geom).read_bytes()
    assert b"comment class 0 b c\ncomment class 1 red_box\n" in data
    assert decode_class_comment("b   c") == "b c"  # as earlier versions read it
