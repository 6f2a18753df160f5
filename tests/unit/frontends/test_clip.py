"""frontend=clip: MaskCLIP features and text embeddings against transformers' own forward pass."""

import json

import pytest
import torch
import torch.nn.functional as F

pytest.importorskip("transformers")

from ffframework.frontends.clip import ClipFrontEnd, ClipTextEncoder, parse_phrases  # noqa: E402
from ffframework.frontends.clip_fixtures import write_clip_checkpoint  # noqa: E402
from ffframework.frontends.clip_weights import preflight  # noqa: E402
from ffframework.plugins.registry import build_by_name  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return write_clip_checkpoint(tmp_path_factory.mktemp("clip") / "tiny", seed=3)


def _library_model(path):
    from transformers import CLIPModel

    return CLIPModel.from_pretrained(str(path), local_files_only=True).eval()


def _library_dense(model, pixels):
    """MaskCLIP's value path computed from the library's full forward pass and its modules."""
    with torch.no_grad():
        out = model.vision_model(
            pixel_values=pixels, output_hidden_states=True, interpolate_pos_encoding=True
        )
        x = out.hidden_states[-2][:, 1:]  # tokens entering the last block
        last = model.vision_model.encoder.layers[-1]
        v = last.self_attn.out_proj(last.self_attn.v_proj(last.layer_norm1(x)))
        return model.visual_projection(model.vision_model.post_layernorm(v))


def test_dense_features_match_the_library_forward(ckpt):
    fe = ClipFrontEnd(str(ckpt))
    assert (fe.feature_dim, fe.stride) == (16, 4)
    rgb = torch.rand(2, 3, 24, 36, generator=torch.Generator().manual_seed(0))
    ours = fe(rgb)  # 24x36 is already a multiple of the patch: no resize
    assert ours.shape == (2, 16, 6, 9)
    model = _library_model(ckpt)
    pixels = (rgb - fe.mean) / fe.std
    ref = F.normalize(_library_dense(model, pixels), dim=-1) * 4.0  # norm sqrt(16)
    ref = ref.transpose(1, 2).reshape(2, 16, 6, 9)
    torch.testing.assert_close(ours, ref, atol=1e-5, rtol=1e-4)
    # norm sqrt(d) by default; normalize=false keeps the projection's own norm
    raw = ClipFrontEnd(str(ckpt), normalize=False)(rgb)
    torch.testing.assert_close(F.normalize(raw, dim=1) * 4.0, ours, atol=1e-5, rtol=1e-4)
    assert not torch.allclose(raw.norm(dim=1), torch.ones(2, 6, 9), atol=1e-2)


def test_text_embeddings_match_the_library(ckpt):
    from transformers import CLIPTokenizer

    fe = ClipFrontEnd(str(ckpt), templates=["a photo of a {}.", "{}"])
    ours = fe.embed_text(["mug", "office chair"])
    assert ours.shape == (2, 16)
    model = _library_model(ckpt)
    tok = CLIPTokenizer.from_pretrained(str(ckpt), local_files_only=True)
    want = []
    for phrase in ("mug", "office chair"):
        per_template = []
        for prompt in (f"a photo of a {phrase}.", phrase):
            ids = tok([prompt], return_tensors="pt")
            with torch.no_grad():
                out = model.get_text_features(**ids)
            emb = out if isinstance(out, torch.Tensor) else out.pooler_output
            per_template.append(F.normalize(emb[0], dim=0))
        want.append(F.normalize(torch.stack(per_template).mean(0), dim=0))
    torch.testing.assert_close(ours, torch.stack(want), atol=1e-5, rtol=1e-4)
    # padding a batch of prompts of different lengths changes nothing
    alone = fe.embed_text(["office chair"])
    torch.testing.assert_close(alone[0], ours[1], atol=1e-5, rtol=1e-4)


def test_maskclip_path_on_a_known_construction(tmp_path):
    """One block, no position embeddings: a patch's feature is a function of its own pixels.

    The feature is then ``proj(ln_post(W_o (W_v ln_1(ln_pre(conv(p) + cls-free)) + b_v) + b_o))``
    written out from the state dict; the library's ordinary output of that patch mixes in
    the other patches through attention, so it changes when they change, MaskCLIP's does not.
    """
    path = write_clip_checkpoint(tmp_path / "one_block", seed=5, layers=1)
    model = _library_model(path)
    state = model.state_dict()
    state["vision_model.embeddings.position_embedding.weight"].zero_()
    model.save_pretrained(str(path))
    fe = ClipFrontEnd(str(path), normalize=False)
    a = torch.rand(1, 3, 16, 16, generator=torch.Generator().manual_seed(1))
    b = torch.rand(1, 3, 16, 16, generator=torch.Generator().manual_seed(2))
    b[..., :4, :4] = a[..., :4, :4]  # same top-left patch, everything else different
    fa, fb = fe(a)[0, :, 0, 0], fe(b)[0, :, 0, 0]
    torch.testing.assert_close(fa, fb, atol=1e-5, rtol=1e-4)

    s = {k: v.float() for k, v in _library_model(path).state_dict().items()}

    def ln(x, name):
        return F.layer_norm(x, x.shape[-1:], s[name + ".weight"], s[name + ".bias"], 1e-5)

    def lin(x, name, bias=True):
        return F.linear(x, s[name + ".weight"], s[name + ".bias"] if bias else None)

    px = (a[..., :4, :4] - fe.mean) / fe.std
    t = F.conv2d(px, s["vision_model.embeddings.patch_embedding.weight"], stride=4).flatten()
    t = ln(t, "vision_model.pre_layrnorm")
    blk = "vision_model.encoder.layers.0."
    v = lin(lin(ln(t, blk + "layer_norm1"), blk + "self_attn.v_proj"), blk + "self_attn.out_proj")
    want = lin(ln(v, "vision_model.post_layernorm"), "visual_projection", bias=False)
    torch.testing.assert_close(fa, want, atol=1e-5, rtol=1e-4)

    lib = _library_model(path)
    with torch.no_grad():
        ha = lib.vision_model(pixel_values=(a - fe.mean) / fe.std, interpolate_pos_encoding=True)
        hb = lib.vision_model(pixel_values=(b - fe.mean) / fe.std, interpolate_pos_encoding=True)
    plain_a, plain_b = ha.last_hidden_state[0, 1], hb.last_hidden_state[0, 1]
    assert (plain_a - plain_b).norm() > 0.05 * plain_a.norm()


def test_any_image_size_and_the_registry(ckpt):
    fe = build_by_name("frontend", "clip", weights=str(ckpt), scale=0.5)
    out = fe(torch.rand(1, 3, 30, 40))
    assert out.shape == (1, 16, *fe.output_size((30, 40)))
    assert tuple(out.shape[-2:]) == (4, 5)
    assert torch.isfinite(out).all()


def test_missing_weights_are_one_clear_line(tmp_path, ckpt, monkeypatch):
    with pytest.raises(ValueError, match=r"^frontend.weights is not set") as err:
        ClipFrontEnd()
    assert "\n" not in str(err.value)
    with pytest.raises(FileNotFoundError, match="frontend.weights=.*no such folder"):
        ClipFrontEnd(str(tmp_path / "nowhere"))
    with pytest.raises(ValueError, match="frontend.weights is not set"):
        preflight(["frontend=clip", "dataset=synthetic"])
    preflight(["frontend=clip", f"frontend.weights={ckpt}"])
    other = tmp_path / "bert"
    other.mkdir()
    (other / "config.json").write_text(json.dumps({"model_type": "bert"}))
    (other / "model.safetensors").write_bytes(b"")
    with pytest.raises(ValueError, match="holds a 'bert' model, expected a Hugging Face CLIPModel"):
        ClipFrontEnd(str(other))
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda n, *a: None if n == "transformers" else real(n, *a)
    )
    with pytest.raises(ImportError, match="needs the 'transformers' package"):
        preflight(["frontend=clip", f"frontend.weights={ckpt}"])


def test_tokenizer_files_are_required_for_text_only(ckpt, tmp_path):
    import shutil

    bare = tmp_path / "no_tokenizer"
    shutil.copytree(ckpt, bare)
    (bare / "vocab.json").unlink()
    fe = ClipFrontEnd(str(bare))  # images need no tokenizer
    with pytest.raises(FileNotFoundError, match="no tokenizer"):
        fe.embed_text(["mug"])


def test_phrases_and_templates_are_checked(ckpt):
    assert parse_phrases(" mug , office   chair") == ["mug", "office chair"]
    for bad in ("", "mug,,chair", "mug,mug"):
        with pytest.raises(ValueError, match="text query"):
            parse_phrases(bad)
    with pytest.raises(ValueError, match="exactly one"):
        ClipFrontEnd(str(ckpt), templates=["no slot"])
    enc = ClipTextEncoder.from_folder(str(ckpt), templates=["{}"])
    assert enc.embed(["a"]).shape == (1, 16)


def test_the_feature_cache_tells_normalised_from_raw_features(ckpt):
    from ffframework.frontends.cache import frontend_fingerprint

    a = frontend_fingerprint(ClipFrontEnd(str(ckpt)))
    assert a == frontend_fingerprint(ClipFrontEnd(str(ckpt)))
    assert a != frontend_fingerprint(ClipFrontEnd(str(ckpt), normalize=False))


def test_nothing_is_downloaded(ckpt, monkeypatch):
    """Model and tokenizer load with every network connection refused."""
    import socket

    def refuse(*args, **kwargs):
        raise AssertionError("frontend=clip tried to open a network connection")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)
    fe = ClipFrontEnd(str(ckpt))
    assert fe.embed_text(["mug"]).shape == (1, 16)


def test_the_command_line_names_the_missing_option(tmp_path, capsys):
    from ffframework.cli.main import main

    assert main(["run", "frontend=clip", f"hydra.run.dir={tmp_path / 'h'}"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "frontend.weights is not set" in err[0]
    assert not (tmp_path / "h").exists()  # stopped before anything was written
