"""``ffusion eval`` end to end: one-click labelling with the fused system against the 2D baseline.

One lockstep run of the specialization protocol on a tiny synthetic orbit scene
(2 instances each of mug, book and ball on a table, one click per class on frame 0,
then a mug-handle click half-way through) is enough for every claim of the protocol:
the fused system beats ``feature_knn_2d`` on mIoU, the clicks label the instances
that were never clicked, the part click splits ``mug`` and the earlier classes
survive the new class. The other tests use the 2D baseline only (no SLAM run), so
the launcher, summary and bad-input paths stay cheap.
"""

from __future__ import annotations

import json
import warnings

import pytest
from spread import run_overrides

from ffframework.cli.eval import summarize_main
from ffframework.cli.main import main as ffusion

pytestmark = pytest.mark.slow

SCENE = [
    "dataset=synthetic",
    "dataset.generator.width=320",
    "dataset.generator.height=240",
    "dataset.generator.frames=24",
    "dataset.generator.instances=2",
    "dataset.generator.classes=[mug,book,ball]",
    "dataset.generator.supersample=1",
    "dataset.generator.table_size=[0.6,0.4]",
    "dataset.generator.orbit_degrees=60",
]
SYSTEM = [
    "frontend=dinov2_s14",
    "scene.hidden_dim=128",
    "renderer.n_coarse=16",
    "renderer.n_fine=8",
    "keyframe=every_n",
    "keyframe.n=4",
    "mapper.bootstrap_iterations=300",
    "mapper.iterations=10",
    "mapper.window=4",
    "mapper.rays_per_frame=200",
    "mapper.feature_rays_per_frame=50",
    "mapper.feature_weight=10",
    "eval.poses=gt",
    *run_overrides(),  # seed and threads: FFUSION_TEST_SEED / FFUSION_TEST_THREADS
]


def _eval(tmp_path, *overrides: str) -> dict:
    out = tmp_path / "out"
    rc = ffusion(
        [
            "eval",
            *SCENE,
            *SYSTEM,
            *overrides,
            f"hydra.run.dir={tmp_path / 'hydra'}",
            f"eval.out={out}",
        ]
    )
    assert rc == 0
    return json.loads((out / "results.json").read_text())


@pytest.fixture(scope="module")
def specialization(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("spec")
    res = _eval(
        tmp,
        "experiment=specialization",
        "eval.scenes=null",
        "eval.methods=[fused,feature_knn_2d]",
        "eval.heads=[feature_nn,semantic_mlp]",
        "eval.count=2",
    )
    return res, res["results"][0]["methods"], tmp / "out"


FUSED = "fused[dinov2_s14]/feature_nn"
SEMANTIC = "fused[dinov2_s14]/semantic_mlp"
BASE = "feature_knn_2d[dinov2_s14]"


@pytest.mark.score
def test_fused_system_beats_the_2d_baseline(specialization, score):
    res, methods, _ = specialization
    # same clicks, same frames, same front-end: fusing the features into the map wins,
    # with the coverage clicks (before the part click) and after the part click
    before = {m: methods[m]["before_part"]["miou"] for m in (FUSED, BASE)}
    score("margin_before_part", before[FUSED] - before[BASE])
    margin = score("margin_after_part", methods[FUSED]["miou"] - methods[BASE]["miou"])
    # thresholds from scripts/score_spread.py (seeds 0-2 x threads 1, 2; this scene):
    assert before[FUSED] - before[BASE] > 0.03, before  # measured 0.084 .. 0.200
    assert margin > 0.02, res["miou"]  # measured 0.067 .. 0.136


@pytest.mark.score
def test_one_click_labels_instances_never_clicked(specialization, score):
    _, methods, _ = specialization
    # each object class has a second instance nobody clicked; scored on those pixels only
    unclicked = methods[FUSED]["before_part"]["unclicked"]
    recall = _recall(unclicked)
    for cls in ("mug", "book", "ball"):  # every value is recorded before any is asserted
        score(f"unclicked_recall[{cls}]", recall[cls])
    base = methods[BASE]["before_part"]["unclicked"]["miou"]
    score("unclicked_miou_margin", unclicked["miou"] - base)
    # measured over seeds 0-2 x threads 1, 2: mug 0.38 .. 0.76, book 0.054 .. 0.46,
    # ball 0.90 .. 1.0 (the book's varies most); mean 0.48 .. 0.70; margin over the
    # 2D baseline 0.136 .. 0.306
    for cls in ("mug", "book", "ball"):
        assert recall[cls] > 0.02, (cls, recall)  # the click reaches every unclicked copy
    assert sum(recall[c] for c in ("mug", "book", "ball")) / 3 > 0.3, recall
    assert unclicked["miou"] > base + 0.05


@pytest.mark.score
def test_part_click_splits_the_class(specialization, score):
    _, methods, _ = specialization
    res = methods[FUSED]
    cm, classes = res["confusion_matrix"], res["classes"]
    handle, mug = classes.index("mug_handle"), classes.index("mug")
    # the handle pixels of every mug (the clicked one's and the others') take the new class
    share = score("handle_recall", cm[handle][handle] / max(sum(cm[handle]), 1))
    ratio = score("handle_vs_mug_ratio", cm[handle][handle] / max(cm[handle][mug], 1))
    assert share > 0.5, cm[handle]  # measured 0.73 .. 0.86 (seeds 0-2 x threads 1, 2)
    assert ratio > 2, cm[handle]  # measured 3.8 .. 18.3


@pytest.mark.xfail(
    strict=False,
    reason="known gap (docs/results.md): one click on a thin handle in a 23x17-cell DINOv2 map "
    "also claims much of the mug bodies and other thin structures, so the split is not clean",
)
@pytest.mark.score
def test_part_split_is_clean(specialization, score):
    _, methods, _ = specialization
    res = methods[FUSED]
    cm, classes = res["confusion_matrix"], res["classes"]
    handle, mug = classes.index("mug_handle"), classes.index("mug")
    body_ratio = cm[mug][mug] / max(cm[mug][handle], 1)
    part_iou = res["part"]["part_iou"]
    score("mug_body_vs_handle_ratio", body_ratio)
    score("part_iou", part_iou)
    # measured over seeds 0-2 x threads 1, 2: body ratio 0.46 .. 0.85, part IoU 0.013 .. 0.016
    assert body_ratio > 1, cm[mug]  # the bodies stay mug
    assert part_iou > 0.1, res["part"]


@pytest.mark.score
def test_adding_a_class_mid_run_keeps_earlier_classes(specialization, score):
    _, methods, _ = specialization
    for m in (FUSED, SEMANTIC):  # every value is recorded before any is asserted
        head = m.split("/")[-1]
        for cls in ("table", "book", "ball"):
            kept = methods[m]["part"]["kept"][cls]
            score(f"kept[{head},{cls}]", -1.0 if kept is None else kept)
            score(f"iou_after[{head},{cls}]", methods[m]["per_class_iou"][cls])
    # measured over seeds 0-2 x threads 1, 2: kept 0.72 .. 1.0 (feature_nn) and
    # 0.67 .. 0.99 (semantic_mlp, its worst the ball); IoU after the part click
    # 0.43 .. 0.76 (feature_nn) and 0.26 .. 0.71 (semantic_mlp, its worst the ball)
    for m in (FUSED, SEMANTIC):
        kept = methods[m]["part"]["kept"]
        # pixels of the earlier classes keep their class or go to the new part class
        for cls in ("table", "book", "ball"):
            assert kept[cls] is not None and kept[cls] > 0.5, (m, kept)
        after = methods[m]["per_class_iou"]
        assert all(after[c] > 0.1 for c in ("table", "book", "ball")), (m, after)


def _recall(score: dict) -> dict:
    cm = score["confusion_matrix"]
    return {
        c: (cm[i][i] / sum(cm[i]) if sum(cm[i]) else 0.0) for i, c in enumerate(score["classes"])
    }


def test_results_files_and_overlays(specialization):
    res, methods, out = specialization
    md = (out / "results.md").read_text()
    assert "| Method | mugs-0 | Mean |" in md or "| Method |" in md
    assert FUSED in md and BASE in md and "Per-class IoU" in md
    for p in res["results"][0]["overlays"]:
        assert (out / p).is_file()
    assert set(res["mean_miou"]) >= {FUSED, BASE, "fused[dinov2_s14]/semantic_mlp"}
    assert f"{FUSED} - {BASE}" in res["margins"]


def test_exploration_scores_later_frames_and_instances_unseen_at_click_time(tmp_path):
    res = _eval(
        tmp_path,
        "experiment=exploration",
        "eval.scenes=null",
        "dataset.generator.trajectory=explore",
        "dataset.generator.table_size=[1.2,0.7]",
        "frontend=random_projection",
        "eval.methods=[feature_knn_2d,feature_knn_2d_centred]",
        "eval.count=3",
        "eval.overlays=0",
    )
    entry = res["results"][0]
    m = entry["methods"]["feature_knn_2d[random_projection]"]
    centred = entry["methods"]["feature_knn_2d_centred[random_projection]"]
    assert centred["frames"] == m["frames"] and 0.0 <= centred["miou"] <= 1.0
    # scored on the second half of the 24-frame run only
    assert len(m["frames"]) == 3 and min(m["frames"]) >= 12, m["frames"]
    unseen = m["unseen"]
    # the explore path reveals instances that frame 0 did not show; only they are scored
    assert 0 < unseen["scored_pixels"] < m["scored_pixels"], (unseen, m["scored_pixels"])
    assert unseen["frames"] == m["frames"] and 0.0 <= unseen["miou"] <= 1.0


def test_bad_clicks_are_dropped_with_warnings_not_a_crash(tmp_path):
    clicks = tmp_path / "clicks.yaml"
    clicks.write_text(
        "- {frame: 0, u: 100.5, v: 150.5, class: table}\n"
        "- {frame: 0, u: 900.0, v: 10.0, class: outside}\n"
        "- {frame: 99, u: 10.0, v: 10.0, class: nowhere}\n"
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = _eval(tmp_path, f"clicks={clicks}", "eval.methods=[feature_knn_2d]", "eval.count=2")
    msgs = " ".join(str(w.message) for w in caught)
    assert "outside the 320x240 image" in msgs and "unknown frame" in msgs
    entry = res["results"][0]
    assert entry["classes"] == ["table"] and len(entry["click_problems"]) == 2


def test_submitit_local_sweep_and_summary(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    rc = ffusion(
        [
            "eval",
            "-m",
            *SCENE,
            "frontend=random_projection",
            "eval.methods=[feature_knn_2d]",
            "eval.count=2",
            "eval.overlays=0",
            "seed=0,1",
            "hydra/launcher=submitit_local",
            "hydra.launcher.timeout_min=10",
            f"hydra.sweep.dir={sweep}",
        ]
    )
    assert rc == 0
    files = sorted(sweep.rglob("results.json"))
    assert len(files) == 2
    assert summarize_main([str(sweep)]) == 0  # `ffusion eval summarize DIR` (CLI dispatch: lead)
    summary = json.loads((sweep / "summary.json").read_text())
    row = summary["rows"]["feature_knn_2d[random_projection]"]
    assert row["Mean"]["n"] == 2 and row["Mean"]["mean"] is not None


@pytest.mark.score
@pytest.mark.shared_data
def test_labelfusion_shelf_is_scored_from_its_label_images(shared_data, tmp_path, score):
    if not (shared_data / "labelfusion-shelf").is_dir():
        pytest.skip("labelfusion-shelf is absent from the shared data")
    out = tmp_path / "out"
    rc = ffusion(
        [
            "eval",
            "experiment=labelfusion_shelf",
            f"dataset.path={shared_data / 'labelfusion-shelf'}",
            "frontend=efficientnet_lite0",
            "eval.methods=[feature_knn_2d]",
            f"hydra.run.dir={tmp_path / 'hydra'}",
            f"eval.out={out}",
        ]
    )
    assert rc == 0
    res = json.loads((out / "results.json").read_text())
    m = res["results"][0]["methods"]["feature_knn_2d[efficientnet_lite0]"]
    assert res["results"][0]["classes"] == ["box", "straws", "background"]
    assert len(m["frames"]) == 4 and m["scored_pixels"] > 0.9 * 4 * 320 * 240
    # the 2D baseline has no seed: 0.492 at every seed and thread count measured
    assert score("box_iou", m["per_class_iou"]["box"]) > 0.3


def test_score_run_scores_a_finished_run_for_its_metrics(tmp_path):
    from ffframework.config.compose import compose_config
    from ffframework.eval.protocols import score_run
    from ffframework.plugins import registry
    from ffframework.slam.loop import run_lockstep
    from ffframework.slam.system import build_system

    cfg = compose_config(
        "run",
        [
            "dataset=synthetic",
            "dataset.generator.width=160",
            "dataset.generator.height=120",
            "dataset.generator.frames=6",
            "dataset.generator.orbit_degrees=10",
            "dataset.generator.supersample=1",
            "frontend=random_projection",
            "frontend.k=16",
            "encoder=fourier",
            "scene.hidden_dim=32",
            "renderer.n_coarse=8",
            "renderer.n_fine=4",
            "tracker=imap",
            "tracker.iterations=3",
            "mapper.bootstrap_iterations=20",
            "mapper.iterations=2",
            "threads=1",
        ],
    )
    dataset = registry.build("dataset", cfg.dataset)
    system = build_system(cfg)
    for c in dataset.clicks():
        system.add_click(c.frame, c.u, c.v, c.cls)
    run_lockstep(system, dataset, progress=False)
    out = score_run(system, dataset, head="feature_nn", min_frames=2, out_dir=tmp_path)
    assert out["head"] == "feature_nn" and 0.0 <= out["miou"] <= 1.0
    assert set(out["per_class_iou"]) == set(system.state.class_names)
    assert (
        out["feature_knn_2d"]["scored_frames"] == out["scored_frames"]
        and out["feature_knn_2d_centred"]["scored_frames"] == out["scored_frames"]
        and 0 not in out["scored_frames"]
    )
    assert len(list((tmp_path / "segmentation").glob("*.png"))) == len(out["scored_frames"])


def test_voxel_fusion_runs_beside_the_2d_baseline(tmp_path, score):
    res = _eval(
        tmp_path,
        "frontend=random_projection",
        "eval.methods=[feature_knn_2d,voxel_fusion]",
        "eval.count=3",
        "eval.overlays=0",
    )
    methods = res["results"][0]["methods"]
    vf, knn = (
        methods["voxel_fusion[random_projection]"],
        methods["feature_knn_2d[random_projection]"],
    )
    assert vf["frames"] == knn["frames"] and vf["scored_pixels"] == knn["scored_pixels"]
    info = vf["info"]
    # no fused run here: the reference poses, every frame integrated
    assert info["poses"].startswith("gt") and info["frames_integrated"] == 24
    assert info["feature_voxels"] > 0
    assert set(vf["per_class_iou"]) == set(knn["per_class_iou"])
    # measured 0.527 at seeds 0 and 1 (reference poses: deterministic but for float kernels)
    assert score("voxel_fusion_miou", vf["miou"]) > 0.4
