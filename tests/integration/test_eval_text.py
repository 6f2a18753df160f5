"""``ffusion eval ... queries=text``: the fused map of frontend=clip scored by class names.

A tiny synthetic scene (table, mug, book, ball), a tiny random CLIP checkpoint whose text
projection is solved so that each class name embeds to that class's mean MaskCLIP feature
over the scene's frames (what real CLIP weights make true by training), one lockstep run
per query mode. The text readout must be scored by the same protocol as the click heads
(same frames, classes, pixels, mIoU), without any click reaching the map. A random
tiny CLIP does not separate this scene's objects (even in 2D), so these tests check the
protocol, not a score; the score of text queries is asserted on the two-box scene
(tests/unit/labels/test_text.py).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from spread import TEST_SEED, run_overrides

pytest.importorskip("transformers")

from ffframework.cli.main import main as ffusion  # noqa: E402
from ffframework.frontends.clip_fixtures import (  # noqa: E402
    set_text_embeddings,
    write_clip_checkpoint,
)
from ffframework.frontends.specs import CLIP_TEMPLATES  # noqa: E402

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scene_and_ckpt(tmp_path_factory):
    from ffframework.datasets.synthetic_dataset import SyntheticDataset
    from ffframework.eval.text_queries import class_phrase
    from ffframework.frontends.clip import ClipFrontEnd

    root = tmp_path_factory.mktemp("eval_text")
    scene = root / "scene"
    rc = ffusion(
        [
            "synth",
            "width=64",
            "height=48",
            "frames=6",
            "instances=1",
            "classes=[mug,book,ball]",
            "supersample=1",
            "table_size=[0.6,0.4]",
            "orbit_degrees=40",
            f"out={scene}",
            f"seed={TEST_SEED}",
            f"hydra.run.dir={root / 'synth'}",
        ]
    )
    assert rc == 0
    ckpt = write_clip_checkpoint(root / "clip", seed=1, patch_size=2, projection_dim=16)
    ds = SyntheticDataset(path=str(scene))
    names = json.loads((scene / "classes.json").read_text())
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        fe = ClipFrontEnd(str(ckpt))
        sums = torch.zeros(len(names), 16)
        for i in range(len(ds)):
            f = ds[i]
            feats = fe(f.rgb.permute(2, 0, 1)[None].float())[0]
            h, w = feats.shape[-2:]
            lab = f.labels.numpy()[1::2, 1::2][:h, :w]  # the label at each cell's centre
            for cid in names:
                sums[int(cid)] += feats[:, torch.from_numpy(lab == int(cid))].sum(dim=1)
    finally:
        torch.set_num_threads(n)
    phrases = [class_phrase(names[str(i)]) for i in range(len(names))]
    assert set_text_embeddings(ckpt, phrases, sums, CLIP_TEMPLATES) < 1e-4
    return scene, ckpt


def _eval(tmp_path, scene, ckpt, *overrides):
    out = tmp_path / "out"
    rc = ffusion(
        [
            "eval",
            "dataset=synthetic",
            f"dataset.path={scene}",
            "frontend=clip",
            f"frontend.weights={ckpt}",
            "encoder=fourier",
            "scene.hidden_dim=64",
            "renderer.n_coarse=16",
            "renderer.n_fine=8",
            "keyframe=every_n",
            "keyframe.n=2",
            "mapper.bootstrap_iterations=40",
            "mapper.iterations=5",
            "mapper.rays_per_frame=256",
            "mapper.feature_rays_per_frame=128",
            "eval.poses=gt",
            "eval.methods=[fused]",
            "eval.heads=[feature_nn]",
            "eval.count=2",
            "eval.overlays=0",
            *run_overrides(),
            *overrides,
            f"hydra.run.dir={tmp_path / 'hydra'}",
            f"eval.out={out}",
        ]
    )
    assert rc == 0
    return json.loads((out / "results.json").read_text())


def _scene_entry(res):
    assert res["scenes"] == ["scene"]
    (entry,) = res["results"]
    return entry


def test_text_queries_are_scored_like_clicks(scene_and_ckpt, tmp_path):
    scene, ckpt = scene_and_ckpt
    entry = _scene_entry(_eval(tmp_path, scene, ckpt, "queries=both"))
    methods = entry["methods"]
    assert set(methods) == {"fused[clip]/feature_nn", "fused[clip]/text"}
    text, clicks = methods["fused[clip]/text"], methods["fused[clip]/feature_nn"]
    # the same protocol: classes, frames and pixels; one map, read out both ways
    for key in ("classes", "frames", "scored_pixels"):
        assert text[key] == clicks[key]
    assert text["classes"] == ["table", "mug", "book", "ball"]
    assert text["info"]["clicks_accepted"] == 4  # queries=both: the clicks reach the map
    conf = np.array(text["confusion_matrix"])
    assert conf.shape == (4, 5) and conf.sum() == text["scored_pixels"]
    assert conf[:, -1].sum() == 0  # text_threshold -1: every pixel takes its best class
    iou = np.diag(conf[:, :4]) / (conf[:, :4].sum(0) + conf.sum(1) - np.diag(conf[:, :4]))
    assert abs(np.mean(iou) - text["miou"]) < 1e-4


def test_text_only_gives_the_map_no_click(scene_and_ckpt, tmp_path):
    scene, ckpt = scene_and_ckpt
    entry = _scene_entry(_eval(tmp_path, scene, ckpt, "queries=text", "eval.text_threshold=1.0"))
    (name,) = entry["methods"]
    assert name == "fused[clip]/text"
    res = entry["methods"][name]
    assert res["info"]["clicks_accepted"] == 0 and res["info"]["classes"] == []
    conf = np.array(res["confusion_matrix"])
    assert conf[:, -1].sum() == res["scored_pixels"]  # no cosine reaches 1: all unlabelled
    assert res["miou"] == 0.0


def test_unknown_query_mode_is_refused(tmp_path, capsys):
    rc = ffusion(["eval", "queries=voice", f"hydra.run.dir={tmp_path}"])
    assert rc == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["ffusion eval: queries must be one of clicks, text, both, got 'voice'"]
