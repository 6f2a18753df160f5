import numpy as np
import pytest

from ffframework.cli.check import main
from ffframework.datasets import fixtures
from ffframework.datasets import io as dio
from ffframework.datasets.check import summary, verdict
from ffframework.datasets.threedmatch import ThreeDMatchDataset


def test_consistent_fixture(tmp_path, capsys):
    root = fixtures.write_threedmatch(tmp_path / "ok", frames=3)
    info = summary(ThreeDMatchDataset(path=str(root)), (0, 1))
    assert info["frames"] == 3 and info["has_poses"] and info["median_nn"] < 0.01
    assert verdict(info).startswith("consistent")
    assert main(["threedmatch", str(root), "stride=1", "--pair", "1", "0"]) == 0
    assert "verdict: consistent" in capsys.readouterr().out


def test_world_to_camera_poses_are_spotted(tmp_path):
    root = fixtures.write_threedmatch(tmp_path / "w2c", frames=3)
    for k in range(3):
        pose = dio.read_matrix(root / f"frame-{k:06d}.pose.txt")
        (root / f"frame-{k:06d}.pose.txt").write_text(dio.format_matrix(np.linalg.inv(pose)))
    info = summary(ThreeDMatchDataset(path=str(root)), (0, 2))
    assert "world-to-camera" in verdict(info)


def test_load_errors_are_reported(tmp_path, capsys):
    assert main(["threedmatch", str(tmp_path / "missing")]) == 1
    assert "does not exist" in capsys.readouterr().err


def test_run_grammar_and_positional_form_agree(tmp_path, capsys):
    root = fixtures.write_threedmatch(tmp_path / "ok", frames=3)
    hydra_form = ["dataset=threedmatch", f"dataset.path={root}", "dataset.stride=1"]
    assert main([*hydra_form, "--pair", "1", "0"]) == 0
    hydra_out = capsys.readouterr().out
    assert main(["threedmatch", str(root), "stride=1", "--pair", "1", "0"]) == 0
    assert capsys.readouterr().out == hydra_out
    assert "frames: 3" in hydra_out and "verdict: consistent" in hydra_out


def test_unknown_dataset_is_named_not_the_argument(tmp_path, capsys):
    assert main(["dataset=nosuch", f"dataset.path={tmp_path}", "--no-scan"]) == 1
    err = capsys.readouterr().err
    assert "'nosuch'" in err and "dataset=" not in err


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["dataset.path=/x"], "no dataset option"),
        (["dataset=threedmatch"], "no dataset folder"),
        (["threedmatch", "/a", "/b"], "unexpected arguments"),
        (["dataset=threedmatch", "dataset.path=/x", "frontend.stride=8"], "dataset.key=value"),
    ],
)
def test_incomplete_arguments_are_refused(argv, match, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and match in capsys.readouterr().err
