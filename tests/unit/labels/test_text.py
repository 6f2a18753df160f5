"""Text queries end to end: a map fused with frontend=clip, queried by phrases (and clicks).

The checkpoint is a tiny random CLIP whose text projection is then solved so that each
object name embeds to that object's mean MaskCLIP feature in the keyframes: with real
weights that is what training made true; here it is made true by construction, so the
query path (prompt ensembling, decoded features, cosine, threshold, clicks) is what the
scores test.
"""

import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from scene_fixture import NAMES, fit_system, object_click
from spread import TEST_SEED, TEST_THREADS, record_score

pytest.importorskip("transformers")

from ffframework.frontends.clip_fixtures import (  # noqa: E402
    set_text_embeddings,
    write_clip_checkpoint,
)
from ffframework.frontends.specs import CLIP_TEMPLATES  # noqa: E402
from ffframework.labels.offline import RelabelSettings, relabel, segment_frames  # noqa: E402
from ffframework.labels.text import (  # noqa: E402
    TextQueries,
    combine_with_clicks,
    segment_frames_with_text,
    text_encoder_for_map,
    text_labels,
    text_scores,
)
from ffframework.mapfile.saved import load_saved_map  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# Spread over seeds 0-2 at 1 and 2 threads (scripts/score_spread.py, 6 runs, 2026-12-22):
MIN_MIOU = 0.6  # text_query miou: 0.728 / 0.731 / 0.734 (min / median / max)
TIGHT = 0.8  # a threshold that only the red box's own pixels reach
MIN_RED_RECALL = 0.5  # text_threshold and text_mix red_recall: 0.687 / 0.771 / 0.783
MAX_OTHER = 0.1  # text_threshold other_labelled: 0.015 / 0.017 / 0.018
MIN_CLICK_RECALL = 0.55  # text_mix blue_recall 1 / 1 / 1, floor_recall 0.774 / 0.785 / 0.820


def _cell_labels(labels: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """Majority object id of each feature cell (255 where the cell mixes objects)."""
    h, w = hw
    sh, sw = labels.shape[0] // h, labels.shape[1] // w
    out = np.full((h, w), 255)
    for i in range(h):
        for j in range(w):
            cell = labels[i * sh : (i + 1) * sh, j * sw : (j + 1) * sw]
            vals, counts = np.unique(cell, return_counts=True)
            if counts.max() == cell.size:
                out[i, j] = vals[counts.argmax()]
    return out


@pytest.fixture(scope="module")
def clip_map(frames, tmp_path_factory):
    """``(map path, checkpoint)``: the two-box scene fused with a tiny CLIP, names -> features."""
    from ffframework.mapfile.system import save_system

    root = tmp_path_factory.mktemp("clip_text")
    # checkpoint seed 1 (fixed): its mean features of the three objects are pairwise at
    # cosine < -0.15, so the scene is separable in its feature space (seeds 0 and 2 put
    # floor and one box at cosine 0.66 / 0.37); the map's fit takes the test seed
    ckpt = write_clip_checkpoint(root / "clip", seed=1, projection_dim=16, patch_size=2)
    n = torch.get_num_threads()
    torch.set_num_threads(TEST_THREADS)
    torch.manual_seed(TEST_SEED)
    try:
        system = fit_system(
            frames,
            steps=150,
            seed=TEST_SEED,
            frontend={"_target_": "ffframework.frontends.clip.ClipFrontEnd", "weights": str(ckpt)},
        )
    finally:
        torch.set_num_threads(n)
    sums = torch.zeros(len(NAMES), 16)
    for kf in system.state.keyframe_list():
        feats = kf.features.float()  # (k, h, w)
        labels = frames[kf.frame_index].labels.numpy()
        cells = _cell_labels(labels, tuple(feats.shape[-2:]))
        for obj in range(len(NAMES)):
            sel = torch.from_numpy(cells == obj)
            sums[obj] += feats[:, sel].sum(dim=1)
    residual = set_text_embeddings(ckpt, list(NAMES), sums, CLIP_TEMPLATES)
    assert residual < 1e-4
    path = root / "map.pt"
    save_system(system, path)
    return path, ckpt


def _miou(pred: np.ndarray, gt: np.ndarray, classes: int) -> float:
    """Mean IoU over the classes present, pixels without ground truth (255, -1) ignored."""
    valid = (gt >= 0) & (gt != 255)
    ious = []
    for c in range(classes):
        p, g = (pred == c) & valid, gt == c
        if g.any():
            ious.append((p & g).sum() / (p | g).sum())
    return float(np.mean(ious))


def _gt(frame, hw):
    lab = frame.labels.numpy()
    h, w = hw
    return lab[:: lab.shape[0] // h, :: lab.shape[1] // w][:h, :w]


def test_text_embeddings_of_the_map_are_the_object_features(clip_map):
    path, _ = clip_map
    m = load_saved_map(path)
    enc = text_encoder_for_map(m.data)
    assert list(enc.templates) == list(CLIP_TEMPLATES)
    emb = enc.embed(list(NAMES))
    # three different directions, each a unit vector
    torch.testing.assert_close(emb.norm(dim=1), torch.ones(3), atol=1e-5, rtol=0)
    assert (emb @ emb.T - torch.eye(3)).abs().max() < 0.999


@pytest.mark.score
def test_phrases_segment_every_object(clip_map, frames):
    path, _ = clip_map
    m = load_saved_map(path)
    queries = TextQueries.encode(text_encoder_for_map(m.data), ",".join(NAMES), threshold=0.0)
    segs = segment_frames_with_text(m, [1, 3, 5], queries, downscale=1)
    miou = np.mean([_miou(segs[f], _gt(frames[f], segs[f].shape), 3) for f in (1, 3, 5)])
    assert record_score("text_query", "miou", miou) > MIN_MIOU
    # phrase ids follow the query order (no clicked classes in the map)
    assert queries.class_names(m.class_names) == list(NAMES)


@pytest.mark.score
def test_threshold_leaves_the_rest_unlabelled(clip_map, frames):
    path, _ = clip_map
    m = load_saved_map(path)
    enc = text_encoder_for_map(m.data)
    loose = TextQueries.encode(enc, "red_box", threshold=-1.0)
    tight = TextQueries.encode(enc, "red_box", threshold=TIGHT)
    f = 3
    a = segment_frames_with_text(m, [f], loose, downscale=1)[f]
    b = segment_frames_with_text(m, [f], tight, downscale=1)[f]
    gt = _gt(frames[f], a.shape)
    assert (a == 0).all()  # threshold -1: every pixel takes the only phrase
    red, other = gt == 1, (gt != 1) & (gt != 255)
    assert record_score("text_threshold", "red_recall", (b[red] == 0).mean()) > MIN_RED_RECALL
    assert record_score("text_threshold", "other_labelled", (b[other] == 0).mean()) < MAX_OTHER


@pytest.mark.score
def test_text_and_clicks_mix(clip_map, frames):
    path, _ = clip_map
    m = load_saved_map(path)
    clicks = [object_click(frames[0], 2, "blue_box"), object_click(frames[0], 0, "floor")]
    relabel(m, clicks, RelabelSettings(steps=150))
    queries = TextQueries.encode(text_encoder_for_map(m.data), "red_box", threshold=TIGHT)
    assert queries.class_names(m.class_names) == ["blue_box", "floor", "red_box"]
    f = 3
    seg = segment_frames_with_text(m, [f], queries, downscale=1)[f]
    by_clicks = segment_frames(m, [f], downscale=1)[f]
    text_only = segment_frames_with_text(
        load_saved_map(path),
        [f],
        TextQueries.encode(text_encoder_for_map(m.data), "red_box", TIGHT),
        downscale=1,
    )[f]
    # the text's pixels are red_box, every other pixel is the clicks' readout
    assert ((seg == 2) == (text_only == 0)).all()
    assert (seg[text_only < 0] == by_clicks[text_only < 0]).all()
    gt = _gt(frames[f], seg.shape)
    assert (by_clicks[gt == 1] == 2).sum() == 0  # clicks alone cannot find the red box
    assert record_score("text_mix", "red_recall", (seg[gt == 1] == 2).mean()) > MIN_RED_RECALL
    assert record_score("text_mix", "blue_recall", (seg[gt == 2] == 0).mean()) > MIN_CLICK_RECALL
    assert record_score("text_mix", "floor_recall", (seg[gt == 0] == 1).mean()) > MIN_CLICK_RECALL


def test_label_command_with_text(clip_map, tmp_path):
    from PIL import Image

    from ffframework.cli.main import main

    path, _ = clip_map
    out = tmp_path / "out"
    rc = main(
        [
            "label",
            f"map={path}",
            "text=red_box,blue_box",
            "text_threshold=0.5",
            "frames=[1]",
            "render_downscale=1",
            f"out={out}",
            f"hydra.run.dir={tmp_path / 'hydra'}",
        ]
    )
    assert rc == 0
    summary = json.loads((out / "label.json").read_text())
    assert summary["class_names"] == ["red_box", "blue_box"]
    assert summary["text"]["phrases"] == ["red_box", "blue_box"]
    counts = summary["frames"]["1"]
    assert counts["red_box"] > 0 and counts["blue_box"] > 0 and counts["unlabelled"] > 0
    ids = np.asarray(Image.open(out / "segmentations" / "labels_000001.png"))
    assert set(np.unique(ids)) <= {0, 1, 255}
    assert int((ids == 0).sum()) == counts["red_box"]


def test_text_queries_need_a_clip_map(fitted, tmp_path, capsys):
    from ffframework.cli.main import main

    _, path = fitted  # fused with random_projection
    m = load_saved_map(path)
    with pytest.raises(ValueError, match="need a map fused with frontend=clip"):
        text_encoder_for_map(m.data)
    rc = main(["label", f"map={path}", "text=mug", f"hydra.run.dir={tmp_path}"])
    assert rc == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "frontend=clip" in err[0]


def test_scores_and_labels():
    feats = torch.tensor([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0], [0.0, 0.0]])
    emb = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    s = text_scores(feats, emb)
    torch.testing.assert_close(s[2], torch.full((2,), 2**-0.5))
    assert s[3].abs().max() == 0  # a ray that rendered nothing matches nothing
    assert text_labels(s, 0.8).tolist() == [0, 1, -1, -1]
    assert text_labels(s, 0.5).tolist()[:2] == [0, 1]
    with pytest.raises(ValueError, match="phrase embeddings"):
        text_scores(feats, torch.zeros(2, 3))
    text = np.array([[0, -1], [-1, 1]])
    clicks = np.array([[2, 2], [3, 3]])
    assert combine_with_clicks(text, clicks).tolist() == [[0, 2], [3, 1]]
    assert combine_with_clicks(text, None) is text
    assert F.normalize(emb, dim=1).shape == (2, 2)


def test_web_ui_text_box(clip_map, tmp_path):
    """The page's text box: POST /api/text sets the query; classes, overlay and counts follow."""
    pytest.importorskip("fastapi")
    import httpx

    from ffframework.labels.text import TextQuerySettings
    from ffframework.ui.map_session import MapSession
    from ffframework.ui.server import WebUI

    path, _ = clip_map
    session = MapSession(
        load_saved_map(path),
        RelabelSettings(steps=50),
        map_path=tmp_path / "map.pt",
        export_dir=tmp_path,
        overlay_width=40,
        text=TextQuerySettings(threshold=0.5),
    )
    token = "t" * 24
    server = WebUI(session, host="127.0.0.1", port=0, token=token)
    server.start()
    try:
        with httpx.Client(
            base_url=server.base_url, headers={"Authorization": f"Bearer {token}"}, timeout=120
        ) as client:
            assert client.get("/api/segmentation", params={"keyframe": 2}).json()["counts"] == {}
            r = client.post("/api/text", json={"text": "red_box, blue_box"})
            assert r.status_code == 200, r.text
            assert r.json() == {"phrases": ["red_box", "blue_box"], "threshold": 0.5}
            state = client.get("/api/state").json()
            assert state["text"] == ["red_box", "blue_box"]
            assert state["classes"] == ["red_box", "blue_box"]
            counts = client.get("/api/segmentation", params={"keyframe": 2}).json()["counts"]
            assert set(counts) == {"red_box", "blue_box"}
            overlay = client.get("/api/image/overlay.png", params={"keyframe": 2})
            rgb = client.get("/api/image/rgb.png", params={"keyframe": 2})
            assert overlay.status_code == 200 and overlay.content != rgb.content
            r = client.post("/api/text", json={"text": "mug,,chair"})
            assert r.status_code == 400 and "non-empty phrases" in r.json()["detail"]
            r = client.post("/api/text", json={"text": "mug", "threshold": 3})
            assert r.status_code == 400 and "cosine in [-1, 1]" in r.json()["detail"]
            assert client.get("/api/state").json()["text"] == ["red_box", "blue_box"]  # unchanged
            assert client.post("/api/text", json={"text": ""}).json()["phrases"] == []
            assert client.get("/api/state").json()["classes"] == []
    finally:
        server.stop()
        session.close()


def test_web_ui_text_needs_a_clip_map(fitted, tmp_path):
    pytest.importorskip("fastapi")
    from ffframework.ui.map_session import MapSession
    from ffframework.ui.session import SessionError

    _, path = fitted
    session = MapSession(load_saved_map(path), map_path=tmp_path / "m.pt", export_dir=tmp_path)
    try:
        with pytest.raises(SessionError, match="need a map fused with frontend=clip"):
            session.set_text_query("mug")
    finally:
        session.close()


@pytest.mark.parametrize(
    ("arg", "phrases"),
    [
        ("text=mug,chair", "mug,chair"),
        ("text=office chair,mug", "office chair,mug"),
        ("text=it's,a \\ b", "it's,a \\ b"),
        ("text=mug", "mug"),
        ("text=a\\", "a\\"),
    ],
)
def test_a_bare_comma_list_is_one_text_value(arg, phrases):
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from ffframework.cli.main import quote_text_override

    parsed = OverridesParser.create().parse_override(quote_text_override(arg))
    assert parsed.value() == phrases
    assert quote_text_override("text=[mug,chair]") == "text=[mug,chair]"
    assert quote_text_override("clicks=a,b") == "clicks=a,b"
