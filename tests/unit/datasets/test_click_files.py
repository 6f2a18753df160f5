import pytest

from ffframework.datasets.clicks import (
    NO_DEPTH,
    NOT_FINITE,
    OUTSIDE,
    Click,
    check_pixel,
    load_clicks,
    save_clicks,
)


@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_round_trip(tmp_path, suffix):
    clicks = [Click(0, 10.5, 20.5, "mug"), Click(3, 1.0, 2.0, "book")]
    path = save_clicks(tmp_path / f"c{suffix}", clicks)
    assert load_clicks(path) == clicks
    assert clicks[0].pixel == (20, 10)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('{"frame": 0}', "list"),
        ('[{"frame": 0, "u": 1, "v": 2}]', "lacks class"),
        ('[{"frame": -1, "u": 1, "v": 2, "class": "a"}]', "non-negative"),
        ('[{"frame": 0, "u": "x", "v": 2, "class": "a"}]', "numbers"),
        ('[{"frame": 0, "u": 1, "v": 2, "class": ""}]', "non-empty"),
        ('[{"frame": 0, "u": 1, "v": 2, "class": "a", "extra": 1}]', "unknown keys"),
    ],
)
def test_bad_files_name_the_entry(tmp_path, text, match):
    p = tmp_path / "bad.json"
    p.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_clicks(p)


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="click file"):
        load_clicks(tmp_path / "none.json")


@pytest.mark.parametrize(
    ("u", "v", "hw", "depth", "kind"),
    [
        (1.5, 2.5, None, None, None),
        (float("nan"), 2.0, None, None, NOT_FINITE),
        (1.0, float("inf"), (10, 20), None, NOT_FINITE),
        (20.0, 2.0, (10, 20), None, OUTSIDE),
        (-0.5, 2.0, (10, 20), None, OUTSIDE),
        (2.0, 10.0, (10, 20), None, OUTSIDE),
        (19.9, 9.9, (10, 20), None, None),
        (1.5, 2.5, (10, 20), "zero", NO_DEPTH),
        (1.5, 2.5, (10, 20), "nan", NO_DEPTH),
        (1.5, 2.5, (10, 20), "ok", None),
    ],
)
def test_check_pixel(u, v, hw, depth, kind):
    import torch

    values = {"zero": 0.0, "nan": float("nan"), "ok": 1.5}
    d = None if depth is None else torch.full((10, 20), values[depth])
    problem = check_pixel(u, v, hw, d)
    assert (problem and problem.kind) == kind
    if problem is not None:
        assert problem.is_error == (kind != NO_DEPTH)
        assert (problem.width, problem.height) == ((None, None) if hw is None else (20, 10))
