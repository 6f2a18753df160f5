"""The click queue on its own: clicks waiting for their frame, undo, the class limit."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from torch import nn

from ffframework.slam.clicks import ClassLimitError, ClickQueue
from ffframework.slam.state import SlamState


def _queue(max_classes: int | None = None) -> ClickQueue:
    scene = SimpleNamespace(max_classes=max_classes)
    return ClickQueue(SlamState(nn.Linear(1, 1), nn.Linear(1, 1), 0.1, 4.0), scene)


def test_clicks_wait_for_their_frame_and_are_taken_once():
    q = _queue()
    with q.lock:
        q.defer(5, 1.0, 2.0, "mug")
        q.defer(7, 3.0, 4.0, "book")
    assert q.has(5) and not q.has(6)
    assert q.take(5) == [(5, 1.0, 2.0, "mug")]
    assert not q.has(5) and q.pending() == [(7, 3.0, 4.0, "book")]


def test_undo_removes_a_pending_click_before_a_recorded_one():
    q = _queue()
    q.state.add_click(0, 1.0, 1.0, "mug")
    q.replace([(9, 2.0, 2.0, "ball")])
    assert q.undo().class_id == -1 and q.pending() == []
    assert q.undo().cls == "mug" and q.state.clicks == []
    with pytest.raises(IndexError):
        q.undo()


def test_rejected_clicks_are_dropped_warned_and_recorded():
    q = _queue()
    q.replace([(3, 1.0, 1.0, "mug")])
    with pytest.warns(
        RuntimeWarning, match="click 'mug' on frame 3 dropped: the frame was skipped"
    ):
        q.reject(3, "was skipped")
    assert q.pending() == [] and q.state.events[-1]["kind"] == "click_rejected"


def test_class_limit_counts_known_and_pending_classes():
    q = _queue(max_classes=2)
    q.state.add_click(0, 1.0, 1.0, "mug")
    q.replace([(4, 1.0, 1.0, "book")])
    q.check_class_limit(["mug", "book"], "clicks.json")
    q.check_class_limit(["ball"], "clicks.json", pending=False)
    with pytest.raises(ClassLimitError, match=r"clicks.json: 3 classes .*max_classes=2"):
        q.check_class_limit(["ball"], "clicks.json")
    assert _queue().capacity() is None
