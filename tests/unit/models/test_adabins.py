"""AdaBins: full-size parameter counts and shapes (spec A.1-A.4), key names (A.9), bins, sizes."""

from __future__ import annotations

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from md4all.config import conf_dir
from md4all.models.adabins import (
    AdaBins,
    MiniViT,
    PixelWiseDotProduct,
    adabins_state_dict,
    load_adabins_checkpoint,
)
from md4all.models.efficientnet import EfficientNet, parameter_count
from md4all.models.normalization import InputNormalizer
from md4all.ops import bin_centers


def tiny(**kwargs) -> AdaBins:
    sizes = dict(n_bins=16, decoder_features=64, decoder_out_channels=16, n_query_channels=16,
                 patch_size=4, embedding_dim=16, num_heads=2, num_layers=1, dim_feedforward=32,
                 regressor_hidden=32) | kwargs
    return AdaBins(EfficientNet(0.25, 0.25, head_channels=32), InputNormalizer(), **sizes)


@pytest.fixture(scope="module")
def full() -> AdaBins:
    return AdaBins(EfficientNet(), InputNormalizer())


class TestFullSize:
    def test_parameter_counts(self, full):
        counts = {p: parameter_count(full, [p]) for p in
                  ("encoder.", "decoder.", "adaptive_bins_layer.", "conv_out.")}
        assert counts == {"encoder.": 28_340_784, "decoder.": 43_993_472,
                          "adaptive_bins_layer.": 5_890_048, "conv_out.": 33_024}
        assert parameter_count(full) == 78_257_328
        vit = "adaptive_bins_layer."
        assert parameter_count(full, [vit + "patch_transformer."]) == 5_577_856
        assert parameter_count(full, [vit + "conv3x3."]) == 147_584
        assert parameter_count(full, [vit + "regressor."]) == 164_608

    def test_adabins_key_names(self, full):
        shapes = {k: tuple(v.shape) for k, v in full.state_dict().items()}
        vit = "adaptive_bins_layer.patch_transformer."
        expected = {
            "encoder.original_model.conv_stem.weight": (48, 3, 3, 3),
            "encoder.original_model.conv_head.weight": (2048, 512, 1, 1),
            "encoder.original_model.bn2.running_var": (2048,),
            "decoder.conv2.weight": (2048, 2048, 1, 1),
            "decoder.up1._net.0.weight": (1024, 2224, 3, 3),
            "decoder.up2._net.0.weight": (512, 1088, 3, 3),
            "decoder.up3._net.0.weight": (256, 552, 3, 3),
            "decoder.up4._net.0.weight": (128, 280, 3, 3),
            "decoder.up4._net.4.running_var": (128,),
            "decoder.conv3.weight": (128, 128, 3, 3),
            vit + "embedding_convPxP.weight": (128, 128, 16, 16),
            vit + "positional_encodings": (500, 128),
            vit + "transformer_encoder.layers.3.self_attn.in_proj_weight": (384, 128),
            vit + "transformer_encoder.layers.3.self_attn.out_proj.weight": (128, 128),
            vit + "transformer_encoder.layers.0.linear1.weight": (1024, 128),
            vit + "transformer_encoder.layers.0.norm2.bias": (128,),
            "adaptive_bins_layer.conv3x3.weight": (128, 128, 3, 3),
            "adaptive_bins_layer.regressor.0.weight": (256, 128),
            "adaptive_bins_layer.regressor.4.weight": (256, 256),
            "conv_out.0.weight": (256, 128, 1, 1),
        }
        assert {k: shapes.get(k) for k in expected} == expected
        encoder_keys = [k for k in shapes if k.startswith("encoder.")]
        assert len(encoder_keys) == 852
        assert all(k.startswith("encoder.original_model.") for k in encoder_keys)
        assert not any("classifier" in k for k in shapes)

    def test_component_shapes(self, full):
        full.eval()
        with torch.no_grad():
            taps = full.encoder(torch.rand(1, 3, 64, 96))
            assert full.decoder(taps).shape == (1, 128, 32, 48)
            widths, maps = full.adaptive_bins_layer(torch.randn(1, 128, 176, 192))
            assert widths.shape == (1, 256) and maps.shape == (1, 128, 176, 192)
            assert full.conv_out(maps).shape == (1, 256, 176, 192)
        assert full.adaptive_bins_layer.token_count(160, 288) == 180  # nuScenes 576x320

    @pytest.mark.slow
    def test_forward_shapes(self, full):
        image = torch.rand(1, 3, 352, 384)  # 176x192 decoder map / 16 -> 11x12 = 132 tokens
        with torch.no_grad():
            edges, depth = full.eval()(image, ["day-clear"])
        assert edges.shape == (1, 257) and depth.shape == (1, 1, 176, 192)
        assert edges[0, 0].item() == pytest.approx(1e-3)
        assert edges[0, -1].item() == pytest.approx(80.0)

    def test_too_few_tokens_is_a_clear_error(self, full):
        with pytest.raises(ValueError, match="8 patch tokens.*n_query_channels \\+ 1 = 129"):
            full(torch.rand(1, 3, 64, 128), ["day-clear"])


class TestBins:
    def test_edges_centres_and_depth_range(self):
        net = tiny(min_depth=0.5, max_depth=40.0).eval()
        with torch.no_grad():
            edges, depth = net(torch.rand(2, 3, 64, 128), ["day-clear"] * 2)
        assert edges.shape == (2, 17) and depth.shape == (2, 1, 32, 64)
        assert torch.all(edges[:, 1:] > edges[:, :-1])
        assert torch.allclose(edges[:, 0], torch.full((2,), 0.5))
        assert torch.allclose(edges[:, -1], torch.full((2,), 40.0))
        centres = bin_centers(edges)
        assert torch.all(depth >= centres.min() - 1e-5) and torch.all(depth <= centres.max() + 1e-5)

    def test_depth_is_the_probability_weighted_centre_sum(self):
        net = tiny().eval()
        x = torch.rand(1, 3, 64, 128)
        with torch.no_grad():
            edges, depth = net.forward_normalized(x)
            maps = net.adaptive_bins_layer(net.decoder(net.encoder(x)))[1]
            p = net.conv_out(maps)
        expected = (p * bin_centers(edges)[:, :, None, None]).sum(1, keepdim=True)
        assert torch.allclose(depth, expected, atol=1e-5)
        assert torch.allclose(p.sum(1), torch.ones_like(p[:, 0]), atol=1e-5)

    @pytest.mark.parametrize("norm", ["linear", "softmax", "sigmoid"])
    def test_bin_widths_are_positive_and_sum_to_one(self, norm):
        vit = MiniViT(in_channels=8, n_query_channels=4, patch_size=2, dim_out=6,
                      embedding_dim=8, num_heads=2, num_layers=1, dim_feedforward=16,
                      regressor_hidden=8, norm=norm).eval()
        with torch.no_grad():
            widths, maps = vit(torch.randn(3, 8, 6, 8))
        assert widths.shape == (3, 6) and maps.shape == (3, 4, 6, 8)
        assert torch.all(widths > 0)
        assert torch.allclose(widths.sum(1), torch.ones(3), atol=1e-6)

    def test_pixelwise_dot_product(self):
        gen = torch.Generator().manual_seed(0)
        x, q = torch.randn(2, 5, 3, 4, generator=gen), torch.randn(2, 7, 5, generator=gen)
        out = PixelWiseDotProduct()(x, q)
        assert torch.allclose(out, torch.einsum("bchw,bqc->bqhw", x, q), atol=1e-6)


class TestSizes:
    def test_too_many_tokens_is_a_clear_error(self):
        with pytest.raises(ValueError, match="max_tokens = 100"):
            tiny(max_tokens=100)(torch.rand(1, 3, 64, 128), ["day-clear"])

    def test_tiny_config_builds_and_runs_at_synthetic_size(self):
        with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
            cfg = compose("train", overrides=["method=supervised", "model=adabins"])
        net = instantiate(cfg.model.depth_net)
        assert isinstance(net, AdaBins) and parameter_count(net) < 1_500_000
        with torch.no_grad():
            edges, depth = net.eval()(torch.rand(2, 3, 64, 128), ["day-clear", "night-clear"])
        assert edges.shape == (2, 33) and depth.shape == (2, 1, 32, 64)
        assert net.normalizer.dataset_stats == ((0.485, 0.456, 0.406), (0.229, 0.224, 0.225))

    def test_parameter_groups_split_encoder_and_head(self):
        net = tiny()
        enc, head = net.encoder_parameters(), net.head_parameters()
        assert len(enc) + len(head) == len(list(net.parameters()))
        assert {id(p) for p in enc}.isdisjoint({id(p) for p in head})


class TestCheckpoints:
    def test_adabins_checkpoint_round_trips(self, tmp_path):
        source, target = tiny(), tiny()
        state = source.state_dict()
        legacy = {}
        for key, value in state.items():  # DDP prefix and the two legacy names of spec A.9
            key = key.replace("adaptive_bins_layer.conv3x3.", "adaptive_bins_layer.embedding_conv.")
            key = key.replace("patch_transformer.embedding_convPxP",
                              "patch_transformer.embedding_encoder")
            legacy[f"module.{key}"] = value
        path = tmp_path / "AdaBins_tiny.pt"
        torch.save({"model": legacy, "optimizer": {}, "epoch": 3}, path)
        load_adabins_checkpoint(target, path)
        assert all(torch.equal(v, state[k]) for k, v in target.state_dict().items())

    def test_state_dict_helper_accepts_a_bare_dict(self):
        assert list(adabins_state_dict({"module.conv_out.0.bias": torch.zeros(1)})) == [
            "conv_out.0.bias"]

    def test_missing_checkpoint_names_the_path(self, tmp_path):
        with pytest.raises(FileNotFoundError, match="nothere.pt"):
            load_adabins_checkpoint(tiny(), tmp_path / "nothere.pt")
