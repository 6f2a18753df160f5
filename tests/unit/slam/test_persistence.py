import pytest
import torch
from room_scene import look_pose, room_frame, small_cfg

from ffframework.mapfile import format as persistence
from ffframework.mapfile.system import resume_system, save_system
from ffframework.renderers.image import render_image
from ffframework.slam.system import OnlineSystem


def _run(n=4, **cfg):
    system = OnlineSystem(small_cfg(**cfg))
    for i in range(n):
        system.process_frame(room_frame(i, look_pose(0.02 * i, 0, 0)))
    return system


def _render(system, pose):
    scene, renderer, _ = system.state.snapshot_map()
    kf = system.state.keyframe_list()[0]
    return render_image(
        scene, kf.intrinsics, pose, system.state.near, system.state.far, renderer=renderer
    )


def test_save_load_round_trip_gives_identical_renders(tmp_path):
    system = _run()
    system.state.add_click(0, 10.5, 20.5, "wall")
    system.mapper.run(None, 1)  # the head grows
    path = save_system(system, tmp_path / "map.pt")
    other = OnlineSystem(small_cfg(seed=5))  # different initialisation
    resume_system(other, path)
    pose = look_pose(0.03, 0.01, 0.0, yaw_deg=2)
    a, b = _render(system, pose), _render(other, pose)
    for key in ("depth", "feature", "semantics"):
        assert torch.equal(a[key], b[key]), key
    assert [k.frame_index for k in other.state.keyframe_list()] == [
        k.frame_index for k in system.state.keyframe_list()
    ]
    for ka, kb in zip(system.state.keyframe_list(), other.state.keyframe_list(), strict=True):
        assert torch.allclose(ka.pose(), kb.pose(), atol=1e-6)
        assert torch.equal(ka.depth, kb.depth) and torch.equal(ka.features, kb.features)
    assert other.state.class_names == ["wall"] and other.scene.num_classes == 1
    assert other.next_frame == 4
    ia, _, pa = system.state.trajectory()
    ib, _, pb = other.state.trajectory()
    assert ia == ib and torch.allclose(pa, pb, atol=1e-6)
    data = persistence.load_map(path)
    assert data["versions"]["ffframework"] and "renderer" in data["config"]


def test_resume_continues_tracking(tmp_path):
    system = _run(3)
    path = save_system(system, tmp_path / "map.pt")
    other = OnlineSystem(small_cfg())
    resume_system(other, path)
    other.process_frame(room_frame(3, look_pose(0.06, 0, 0)))
    assert other.state.counters["frames"] == 4
    assert 3 in other.state.poses


def test_interrupted_save_leaves_the_previous_map_intact(tmp_path, monkeypatch):
    system = _run(2)
    path = save_system(system, tmp_path / "map.pt")
    before = path.read_bytes()
    real_save = torch.save

    def crash(obj, fh, *a, **k):
        fh.write(b"half a map")
        raise KeyboardInterrupt("power cut")

    monkeypatch.setattr(torch, "save", crash)
    system.process_frame(room_frame(2, look_pose(0.04, 0, 0)))
    with pytest.raises(KeyboardInterrupt):
        save_system(system, path)
    monkeypatch.setattr(torch, "save", real_save)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["map.pt"]  # no temporary file left
    persistence.load_map(path)


def test_incompatible_files_fail_clearly(tmp_path):
    system = _run(1)
    path = save_system(system, tmp_path / "map.pt")
    data = torch.load(path, weights_only=True)
    data["format_version"] = 99
    torch.save(data, tmp_path / "future.pt")
    with pytest.raises(persistence.MapFormatError, match="format version 99"):
        persistence.load_map(tmp_path / "future.pt")
    torch.save({"weights": torch.zeros(1)}, tmp_path / "other.pt")
    with pytest.raises(persistence.MapFormatError, match="not an ffframework map"):
        persistence.load_map(tmp_path / "other.pt")
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(persistence.MapFormatError, match="not a readable"):
        persistence.load_map(tmp_path / "junk.pt")
    with pytest.raises(FileNotFoundError):
        persistence.load_map(tmp_path / "missing.pt")
    wider = OnlineSystem(small_cfg(features=False))
    with pytest.raises(persistence.MapFormatError, match="front-end and renderer"):
        resume_system(wider, path)


# ---------------------------------------------------------------------- maps are data


@pytest.fixture(scope="module")
def saved_map(tmp_path_factory):
    """One small map (two frames, a web token in its config), shared by the tests below."""
    system = _run(2, web={"host": "0.0.0.0", "token": "s3cret-t0ken"})
    return save_system(system, tmp_path_factory.mktemp("saved") / "map.pt")


def _saved(tmp_path, saved_map):
    import shutil

    return shutil.copy(saved_map, tmp_path / "map.pt")


def _resave(data, path):
    """Write a crafted payload with a *valid* checksum: only the content checks can refuse it."""
    payload = {k: v for k, v in data.items() if k not in ("format", "format_version", "checksum")}
    return persistence.save_map(path, payload)


def _one_line_error(path):
    from ffframework.mapfile.saved import load_saved_map

    with pytest.raises(persistence.MapFormatError) as info:
        load_saved_map(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg
    return msg


def test_map_records_registered_options_and_no_web_token(tmp_path, saved_map):
    from ffframework.mapfile.saved import load_saved_map

    path = _saved(tmp_path, saved_map)
    assert b"s3cret-t0ken" not in path.read_bytes()
    data = persistence.load_map(path)
    assert "s3cret-t0ken" not in data["config"]
    comps = data["components"]
    assert comps["scene"]["option"] == "imap_mlp" and comps["renderer"]["option"] == "latent"
    assert (
        comps["scene"]["config"]["hidden_dim"] == 32 and "_target_" not in comps["scene"]["config"]
    )
    assert len(data["checksum"]["hex"]) == 64
    m = load_saved_map(path)
    assert type(m.scene).__name__ == "ImapMLP" and len(m.keyframes) >= 1


@pytest.mark.parametrize(
    "craft",
    ["foreign_target", "unknown_option", "unknown_key", "wrong_type", "v1_foreign_target"],
)
def test_crafted_components_are_refused_and_nothing_runs(tmp_path, saved_map, craft):
    import yaml

    path = _saved(tmp_path, saved_map)
    victim = tmp_path / "created_by_the_map.txt"
    data = persistence.load_map(path)
    scene = data["components"]["scene"]
    if craft == "foreign_target":
        scene["config"].update({"_target_": "builtins.open", "file": str(victim), "mode": "w"})
        expect = "_target_"
    elif craft == "unknown_option":
        scene["option"] = "open"
        expect = "unknown scene 'open'"
    elif craft == "unknown_key":
        scene["config"]["file"] = str(victim)
        expect = "unknown setting 'file'"
    elif craft == "wrong_type":
        scene["config"]["hidden_dim"] = "32; import os"
        expect = "hidden_dim: expected int"
    else:  # an old-format map whose config names another callable
        cfg = yaml.safe_load(data["config"])
        cfg["scene"] = {"_target_": "builtins.open", "file": str(victim), "mode": "w"}
        data["config"] = yaml.safe_dump(cfg)
        del data["components"]
        expect = "no registered scene option"
    bad = _resave(data, tmp_path / "bad.pt")
    if craft == "v1_foreign_target":
        raw = torch.load(bad, weights_only=True)
        raw.update(format_version=1)
        raw.pop("checksum")
        torch.save(raw, bad)
    msg = _one_line_error(bad)
    assert expect in msg, msg
    assert not victim.exists()


def test_old_format_maps_with_registered_targets_still_load(tmp_path, saved_map):
    import yaml

    from ffframework.mapfile.saved import load_saved_map

    path = _saved(tmp_path, saved_map)
    raw = torch.load(path, weights_only=True)
    raw.update(format_version=1)
    for key in ("checksum", "components"):
        raw.pop(key)
    assert (
        yaml.safe_load(raw["config"])["scene"]["_target_"] == "ffframework.scene.imap_mlp.ImapMLP"
    )
    torch.save(raw, tmp_path / "v1.pt")
    m = load_saved_map(tmp_path / "v1.pt")
    assert type(m.scene).__name__ == "ImapMLP"
    assert m.updated_payload()["components"]["scene"]["option"] == "imap_mlp"  # re-saved as v2


def test_maps_naming_the_trackers_old_places_load_and_rebuild_their_system(tmp_path, saved_map):
    # maps saved before the trackers moved to ffframework.trackers name the old paths
    import yaml
    from omegaconf import OmegaConf

    from ffframework.mapfile.saved import load_saved_map, resolve_component

    data = persistence.load_map(_saved(tmp_path, saved_map))
    new = "ffframework.trackers.imap.ImapTracker"
    assert f"_target_: {new}" in data["config"]
    data["config"] = data["config"].replace(new, "ffframework.slam.tracker.ImapTracker")
    old_map = _resave(data, tmp_path / "old.pt")
    assert type(load_saved_map(old_map).scene).__name__ == "ImapMLP"  # export / label
    cfg = yaml.safe_load(persistence.load_map(old_map)["config"])
    assert cfg["tracker"]["_target_"] == "ffframework.slam.tracker.ImapTracker"
    assert resolve_component("tracker", cfg["tracker"])[0] == "imap"  # format 1's way
    assert persistence.components_payload(cfg)["tracker"]["option"] == "imap"  # re-saved
    with pytest.warns(FutureWarning, match="has moved to 'ffframework.trackers.imap"):
        system = OnlineSystem(OmegaConf.create(cfg))  # the map's own config builds its system
    assert type(system.tracker).__name__ == "ImapTracker"
    resume_system(system, old_map)
    system.process_frame(room_frame(2, look_pose(0.04, 0, 0)))
    assert system.state.counters["frames"] == 3 and 2 in system.state.poses


def test_corrupt_map_files_are_one_line_errors(tmp_path, saved_map):
    import random

    path = _saved(tmp_path, saved_map)
    blob = path.read_bytes()
    rng = random.Random(13)
    for i in range(8):  # flipped bytes anywhere: unreadable, or the checksum does not match
        b = bytearray(blob)
        at = rng.randrange(len(b) // 8, len(b) - 64)
        for j in range(at, at + 4):
            b[j] ^= 0xFF
        (tmp_path / f"flip{i}.pt").write_bytes(bytes(b))
        _one_line_error(tmp_path / f"flip{i}.pt")
    (tmp_path / "trunc.pt").write_bytes(blob[: len(blob) // 2])
    assert "not a readable" in _one_line_error(tmp_path / "trunc.pt")
    (tmp_path / "text.pt").write_text("not a map\nat all\n")
    assert "not a readable" in _one_line_error(tmp_path / "text.pt")
    data = persistence.load_map(path)
    data["keyframes"][0]["depth"][3, 4] = float("nan")  # re-saved with a valid checksum
    assert "non-finite" in _one_line_error(_resave(data, tmp_path / "nan.pt"))
    data = persistence.load_map(path)
    data["scene"][next(iter(data["scene"]))].view(-1)[0] = float("inf")
    assert "non-finite" in _one_line_error(_resave(data, tmp_path / "inf.pt"))


def test_checksum_mismatch_is_named(tmp_path, saved_map):
    path = _saved(tmp_path, saved_map)
    raw = torch.load(path, weights_only=True)
    raw["keyframes"][0]["depth"] += 0.5  # edited after saving, checksum kept
    torch.save(raw, tmp_path / "edited.pt")
    assert "checksum mismatch" in _one_line_error(tmp_path / "edited.pt")


def test_stale_temp_files_are_removed_and_output_modes_agree(tmp_path, saved_map):
    import os
    import time

    old = time.time() - 3600
    stale = [tmp_path / ".map.pt.999999999.0a1b2c3d.tmp", tmp_path / ".map.pt.k2j4h5g6.tmp"]
    keep = [
        tmp_path / f".map.pt.{os.getpid()}.deadbeef.tmp",  # this process's own
        tmp_path / ".notes.txt.999999999.0a1b2c3d.tmp",  # another file's
        tmp_path / "map.pt.bak",
    ]
    for p in [*stale, *keep]:
        p.write_bytes(b"x" * 1000)
        os.utime(p, (old, old))
    persistence.save_map(tmp_path / "map.pt", persistence.load_map(saved_map))
    assert not any(p.exists() for p in stale)
    assert all(p.exists() for p in keep)
    persistence.write_json(tmp_path / "metrics.json", {"status": "ok"})
    persistence.write_text(tmp_path / "note.txt", "x")
    modes = {p.name: p.stat().st_mode & 0o777 for p in tmp_path.glob("[!.]*") if p.suffix != ".bak"}
    assert set(modes.values()) == {persistence.file_mode()}, modes
    assert persistence.file_mode() & 0o044  # readable by the group/others as any output


def test_resume_keeps_the_records_of_skipped_and_lost_frames(tmp_path):
    system = _run(3)
    with pytest.warns(RuntimeWarning, match="frame 3 skipped"):
        system.skip_frame(3, "no valid depth", "/data/depth/000003.png")
    system.lost_reasons[2] = "diverged: loss grew 9x"
    path = save_system(system, tmp_path / "map.pt")
    other = OnlineSystem(small_cfg())
    resume_system(other, path)
    assert other.skipped_frames == system.skipped_frames
    assert other.lost_reasons == {2: "diverged: loss grew 9x"}
    bad = persistence.load_map(path)
    bad["skipped_frames"] = [{"frame": "three", "reason": 1}]
    with pytest.raises(persistence.MapFormatError, match="skipped_frames"):
        persistence.validate_payload(bad, path)


def test_a_removed_setting_loads_at_its_old_default_and_is_refused_otherwise():
    from ffframework.mapfile.saved import drop_removed_settings

    kept = drop_removed_settings("renderer", {"n_coarse": 8, "decoder_hidden": 0})
    assert kept == {"n_coarse": 8}
    assert drop_removed_settings("encoder", {"decoder_hidden": 3}) == {"decoder_hidden": 3}
    with pytest.raises(ValueError, match=r"renderer\.decoder_hidden=256"):
        drop_removed_settings("renderer", {"decoder_hidden": 256})
    with pytest.raises(ValueError, match=r"scene\.density_activation='softplus'"):
        drop_removed_settings("scene", {"density_activation": "softplus"})


def test_a_grid_map_maps_saves_loads_and_refuses_a_table_of_the_wrong_size(tmp_path):
    from omegaconf import OmegaConf

    from ffframework.mapfile.saved import load_saved_map
    from ffframework.plugins import registry
    from ffframework.scene.grid import GridField

    grid = {"hidden_dim": 16, "latent_dim": 16, "num_levels": 4, "log2_hashmap_size": 10}
    scene = OmegaConf.to_container(registry.config_for("scene", "grid", grid))
    system = _run(3, scene=scene)
    assert isinstance(system.scene, GridField) and system.encoder is None
    names = [g["name"] for g in system.mapper.optimizer.param_groups]
    assert names == ["grid", "decoder", "renderer", "poses"]
    lrs = {g["name"]: g["lr"] for g in system.mapper.optimizer.param_groups}
    assert lrs["grid"] == pytest.approx(system.scene.grid_lr_scale * lrs["decoder"])
    assert system.state.counters["mapping_steps"] > 0
    path = save_system(system, tmp_path / "map.pt")
    loaded = load_saved_map(path)
    assert isinstance(loaded.scene, GridField)
    torch.testing.assert_close(loaded.scene.grid.table, system.scene.grid.table)
    pts = torch.rand(32, 3)
    with torch.no_grad():
        a, b = loaded.scene(pts), system.scene.eval()(pts)
    torch.testing.assert_close(a.density, b.density)
    torch.testing.assert_close(a.latent, b.latent)

    bad = persistence.load_map(path)
    bad["scene"]["grid.table"] = bad["scene"]["grid.table"][:-5]
    persistence.save_map(tmp_path / "bad.pt", bad)
    with pytest.raises(persistence.MapFormatError, match="cannot rebuild|grid"):
        load_saved_map(tmp_path / "bad.pt")
