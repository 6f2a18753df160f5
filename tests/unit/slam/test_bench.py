import pytest
from room_scene import look_pose, room_frame

from ffframework.bench.slam import PingPong, per_frame_curve, table


class _Seq:
    name = "seq"
    intrinsics = None

    def __init__(self, n):
        self.frames = [room_frame(i, look_pose(0.01 * i, 0, 0)) for i in range(n)]

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, i):
        return self.frames[i]


def test_pingpong_is_a_continuous_stream():
    pp = PingPong(_Seq(4), 10, fps=30.0)
    assert [pp.source_index(i) for i in range(10)] == [0, 1, 2, 3, 2, 1, 0, 1, 2, 3]
    f = pp[4]
    assert f.index == 4 and f.timestamp == pytest.approx(4 / 30)
    assert float(f.pose_gt[0, 3]) == pytest.approx(0.02)
    assert len(pp) == 10 and pp.timestamps()[-1] == pytest.approx(9 / 30)
    with pytest.raises(IndexError):
        pp[10]
    with pytest.raises(ValueError):
        PingPong(_Seq(1), 3, 30.0)


def test_table_has_the_records_and_the_machine():
    rec = {"case": "lockstep", "sequence": "s", "stride": 2, "frames": 3, "ate_rmse_cm": 2.5}
    info = {"processor": "cpu", "cpu_count": 2, "torch": "2", "device": "cpu", "date": "today"}
    body = table([rec], info)
    assert "| lockstep | s | 2 | 3 |" in body and "2 cores" in body


def test_table_goes_into_the_pages_slam_section(tmp_path):
    import json

    from ffframework.bench.slam import main

    rec = {"case": "lockstep", "sequence": "s", "stride": 4, "frames": 3, "ate_rmse_cm": 2.5}
    info = {"processor": "cpu", "cpu_count": 2, "torch": "2", "device": "cpu", "date": "today"}
    saved = tmp_path / "slam.json"
    saved.write_text(json.dumps({"records": [rec], "machine": info}))
    page = tmp_path / "page.md"
    page.write_text("# Page\n\nhand-written\n")
    assert main(["--from-json", str(saved), "--out", str(tmp_path / "o.json")]) == 2
    assert main(["--from-json", str(saved), "--out", "-", "--table", str(page)]) == 0
    text = page.read_text()
    assert "hand-written" in text and "<!-- bench:slam -->" in text
    assert "| lockstep | s | 4 | 3 |" in text


def test_per_frame_curve_means_each_part_of_the_run():
    assert per_frame_curve([0.1] * 5 + [0.3] * 5, parts=2) == [100.0, 300.0]
    assert per_frame_curve([0.002, 0.004], parts=10) == [2.0, 4.0]
    assert per_frame_curve([]) == []


_PEAK_RSS_CHECK = """
from ffframework.bench.slam import peak_rss_mb, reset_peak_rss
reset_peak_rss()
before = peak_rss_mb()
blob = bytearray(200 * 2**20)  # touched: 200 MiB resident
blob[::4096] = b"x" * len(blob[::4096])
grown = peak_rss_mb()
del blob
reset = reset_peak_rss()
after = peak_rss_mb()
print(before, grown, after if reset else -1.0)
"""


def test_peak_rss_is_reported_and_reset_per_case():
    import subprocess
    import sys

    if not sys.platform.startswith("linux"):
        pytest.skip("per-case peak memory needs Linux's /proc")
    # a fresh interpreter: in a worker that earlier tests left with freed but resident
    # memory, the allocator can place the 200 MiB there and the peak does not move
    out = subprocess.run(
        [sys.executable, "-c", _PEAK_RSS_CHECK], capture_output=True, text=True, check=True
    ).stdout.split()
    before, grown, after = (float(v) for v in out)
    assert grown >= before + 150
    if after >= 0:
        assert after < grown - 150


def test_bad_arguments_are_refused_naming_the_option(tmp_path, capsys):
    from ffframework.bench.slam import SEQUENCES, main

    assert "tum-fr1-xyz" in SEQUENCES
    out = ["--out", str(tmp_path / "x.json")]
    assert main(["--strides", "0,2", *out]) == 2
    assert "--strides" in capsys.readouterr().out
    assert main(["--sequences", "nowhere", "--data", str(tmp_path), *out]) == 2
    assert "--sequences" in capsys.readouterr().out
    assert main(["--sequences", "tum-fr1-xyz", "--data", str(tmp_path), *out]) == 2
    assert "not found under" in capsys.readouterr().out
    assert not (tmp_path / "x.json").exists()


def test_a_generated_orbit_is_a_sequence_of_its_own(tmp_path):
    import json

    from ffframework.bench.slam import DEFAULT_SEQUENCES, main
    from ffframework.datasets.synthetic import generate_scene

    assert "synthetic-orbit" not in DEFAULT_SEQUENCES  # not in ../shared/data: made first
    scene = {"width": 80, "height": 60, "frames": 5, "orbit_degrees": 10.0, "seed": 0}
    generate_scene(tmp_path / "data" / "synthetic-orbit", scene)
    out = tmp_path / "orbit.json"
    argv = ["--data", str(tmp_path / "data"), "--sequences", "synthetic-orbit", "--frames", "4"]
    argv += ["--trackers", "rgbd_odometry", "--skip-realtime", "--no-fidelity", "--out", str(out)]
    argv += ["features=false", "mapper.bootstrap_iterations=5", "mapper.iterations=1"]
    argv += ["mapper.final_iterations=3"]
    assert main(argv) == 0
    (rec,) = json.loads(out.read_text())["records"]
    assert rec["sequence"] == "synthetic-orbit" and rec["frames"] == 4
    assert rec["ate_rmse_cm"] is not None and rec["ate_rmse_cm"] >= 0
    assert len(rec["frame_ms_curve"]) == 4
    assert len(rec["ate_curve_cm"]) == 4 and min(rec["ate_curve_cm"]) >= 0  # one per frame
    assert rec["final_s"] > 0  # the final pass ran, after the clocks of the frames
