import pytest
from room_scene import look_pose, room_frame

from ffframework.bench.slam import PingPong, _body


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


def test_docs_body_has_the_table_and_the_targets():
    rec = {"case": "lockstep", "sequence": "s", "frames": 3, "ate_rmse_cm": 2.5, "tracking_hz": 4.0}
    info = {"processor": "cpu", "cpu_count": 2, "torch": "2", "device": "cpu", "date": "today"}
    body = _body([rec], info, "a note")
    assert "| lockstep | s | 3 |" in body and "<= 3 cm" in body and "a note" in body
