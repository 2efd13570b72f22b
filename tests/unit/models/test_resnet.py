"""ResNetEncoder: torchvision key layout, parameter counts, features, ImageNet weight loading."""

from __future__ import annotations

import math

import pytest
import torch

from md4all.models.resnet import ResNetEncoder
from md4all.models.weights import load_matching, load_state_dict_source


def _bn(prefix: str, ch: int, counter: bool) -> dict[str, tuple[int, ...]]:
    keys = {f"{prefix}.{name}": (ch,) for name in ("weight", "bias", "running_mean", "running_var")}
    if counter:
        keys[f"{prefix}.num_batches_tracked"] = ()
    return keys


def torchvision_layout(
    blocks: tuple[int, ...], bottleneck: bool, in_ch: int = 3, counter: bool = True
) -> dict[str, tuple[int, ...]]:
    """Key -> shape of torchvision's resnet{18,34,50} state dict, from its documented layout."""
    keys = {"conv1.weight": (64, in_ch, 7, 7)} | _bn("bn1", 64, counter)
    inplanes = 64
    for stage, (planes, count) in enumerate(zip((64, 128, 256, 512), blocks, strict=True), start=1):
        out = planes * 4 if bottleneck else planes
        for b in range(count):
            p = f"layer{stage}.{b}"
            if bottleneck:
                convs = [(planes, inplanes, 1), (planes, planes, 3), (out, planes, 1)]
            else:
                convs = [(planes, inplanes, 3), (planes, planes, 3)]
            for n, (o, i, k) in enumerate(convs, start=1):
                keys[f"{p}.conv{n}.weight"] = (o, i, k, k)
                keys |= _bn(f"{p}.bn{n}", o, counter)
            if b == 0 and (stage > 1 or inplanes != out):
                keys[f"{p}.downsample.0.weight"] = (out, inplanes, 1, 1)
                keys |= _bn(f"{p}.downsample.1", out, counter)
            inplanes = out
    return keys | {"fc.weight": (1000, inplanes), "fc.bias": (1000,)}


def _shapes(module: torch.nn.Module) -> dict[str, tuple[int, ...]]:
    return {k: tuple(v.shape) for k, v in module.state_dict().items()}


def _imagenet_file(tmp_path, **layout) -> tuple[object, dict[str, torch.Tensor]]:
    """A random torchvision-format file (no num_batches_tracked, like resnet18-f37072fd.pth)."""
    gen = torch.Generator().manual_seed(0)
    shapes = torchvision_layout((2, 2, 2, 2), False, counter=False, **layout)
    state = {k: 0.1 * torch.randn(s, generator=gen) for k, s in shapes.items()}
    for k, v in state.items():
        if v.dim() == 4:  # conv: keep activations O(1) through the depth (He scale)
            state[k] = v * 10 * math.sqrt(2 / v[0].numel())
        elif v.dim() == 1 and k.endswith(("running_var", ".weight")):  # BN scale and variance
            state[k] = 1 + v.abs()
    path = tmp_path / "resnet18.pth"
    torch.save(state, path)
    return path, state


class TestLayout:
    def test_resnet18_keys_and_shapes_equal_torchvision(self):
        enc = ResNetEncoder(18)
        expected = torchvision_layout((2, 2, 2, 2), bottleneck=False)
        assert _shapes(enc.encoder) == expected
        assert list(enc.encoder.state_dict()) == list(expected)  # same order too
        assert len(list(enc.encoder.parameters())) == 62
        assert len(expected) == 62 + 3 * 20

    def test_resnet18_specific_keys(self):
        sd = ResNetEncoder(18).state_dict()
        assert sd["encoder.layer2.0.downsample.0.weight"].shape == (128, 64, 1, 1)
        assert sd["encoder.fc.weight"].shape == (1000, 512)
        assert sd["encoder.conv1.weight"].shape == (64, 3, 7, 7)
        assert "encoder.layer1.0.downsample.0.weight" not in sd

    @pytest.mark.parametrize(
        ("layers", "blocks", "bottleneck", "count"),
        [
            (18, (2, 2, 2, 2), False, 11_689_512),
            (34, (3, 4, 6, 3), False, 21_797_672),
            (50, (3, 4, 6, 3), True, 25_557_032),
        ],
    )
    def test_parameter_counts(self, layers, blocks, bottleneck, count):
        enc = ResNetEncoder(layers)
        assert sum(p.numel() for p in enc.parameters()) == count
        assert _shapes(enc.encoder) == torchvision_layout(blocks, bottleneck)

    def test_num_ch_enc(self):
        assert ResNetEncoder(18).num_ch_enc == [64, 64, 128, 256, 512]
        assert ResNetEncoder(50).num_ch_enc == [64, 256, 512, 1024, 2048]

    def test_two_image_conv1(self):
        enc = ResNetEncoder(18, num_input_images=2)
        assert enc.state_dict()["encoder.conv1.weight"].shape == (64, 6, 7, 7)

    def test_fc_kept_only_for_standard_widths(self):
        small = ResNetEncoder(18, stage_widths=(32, 32, 64, 128, 256), blocks_per_stage=(1,) * 4)
        assert not any(k.startswith("encoder.fc") for k in small.state_dict())
        assert "encoder.fc.weight" not in ResNetEncoder(18, keep_fc=False).state_dict()
        forced = ResNetEncoder(18, stage_widths=(32, 32, 64, 128, 256), keep_fc=True)
        assert forced.state_dict()["encoder.fc.weight"].shape == (1000, 256)

    def test_small_preset_blocks(self):
        small = ResNetEncoder(18, stage_widths=(32, 32, 64, 128, 256), blocks_per_stage=(1,) * 4)
        sd = small.state_dict()
        assert "encoder.layer1.1.conv1.weight" not in sd
        assert "encoder.layer1.0.downsample.0.weight" not in sd
        assert sd["encoder.layer4.0.downsample.0.weight"].shape == (256, 128, 1, 1)
        assert small.num_ch_enc == [32, 32, 64, 128, 256]

    def test_init_like_torchvision(self):
        torch.manual_seed(0)
        enc = ResNetEncoder(18)
        w = enc.encoder.layer3[0].conv1.weight  # fan_out = 256 * 3 * 3
        assert w.std().item() == pytest.approx(math.sqrt(2 / (256 * 9)), rel=0.05)
        assert w.mean().abs().item() < 1e-3
        assert torch.all(enc.encoder.layer2[1].bn2.weight == 1)
        assert torch.all(enc.encoder.layer2[1].bn2.bias == 0)

    @pytest.mark.parametrize("kwargs", [{"num_layers": 101}, {"stage_widths": (64, 64)}])
    def test_bad_arguments(self, kwargs):
        with pytest.raises(ValueError):
            ResNetEncoder(**kwargs)


class TestForward:
    @pytest.mark.parametrize(("layers", "mult"), [(18, 1), (50, 4)])
    def test_feature_shapes(self, layers, mult):
        feats = ResNetEncoder(layers)(torch.rand(2, 3, 64, 128))
        expected = [(2, 64, 32, 64)] + [
            (2, c * mult, 64 // s, 128 // s) for c, s in ((64, 4), (128, 8), (256, 16), (512, 32))
        ]
        assert [tuple(f.shape) for f in feats] == expected

    def test_first_feature_is_relu_bn_conv(self):
        enc = ResNetEncoder(18).eval()
        x = torch.rand(1, 3, 64, 64)
        e = enc.encoder
        ref = torch.relu(e.bn1(e.conv1(x)))
        torch.testing.assert_close(enc(x)[0], ref)

    def test_wrong_channels(self):
        with pytest.raises(ValueError, match=r"\[B,6,H,W\].*\[1, 3, 64, 64\]"):
            ResNetEncoder(18, num_input_images=2)(torch.rand(1, 3, 64, 64))


class TestWeights:
    def test_loads_torchvision_file_strictly(self, tmp_path):
        path, state = _imagenet_file(tmp_path)
        for source in (str(path), path, path.as_uri()):
            enc = ResNetEncoder(18, weights=source)
            sd = enc.encoder.state_dict()
            for k, v in state.items():
                torch.testing.assert_close(sd[k], v, rtol=0, atol=0)

    def test_own_state_dict_round_trips(self, tmp_path):
        source = ResNetEncoder(18)
        source.encoder.bn1.num_batches_tracked.fill_(7)
        torch.save(source.encoder.state_dict(), tmp_path / "own.pth")
        loaded = ResNetEncoder(18, weights=str(tmp_path / "own.pth"))
        for k, v in source.state_dict().items():
            torch.testing.assert_close(loaded.state_dict()[k], v, rtol=0, atol=0)

    def test_two_image_rule(self, tmp_path):
        path, state = _imagenet_file(tmp_path)
        two = ResNetEncoder(18, num_input_images=2, weights=str(path)).eval()
        one = ResNetEncoder(18, weights=str(path)).eval()
        conv1 = two.encoder.conv1.weight
        torch.testing.assert_close(conv1[:, :3], state["conv1.weight"] / 2)
        torch.testing.assert_close(conv1[:, 3:], state["conv1.weight"] / 2)
        x = torch.rand(1, 3, 64, 64)
        with torch.no_grad():
            for f2, f1 in zip(two(torch.cat([x, x], 1)), one(x), strict=True):
                torch.testing.assert_close(f2, f1, rtol=1e-4, atol=1e-4)

    def test_wrong_shape_names_key(self, tmp_path):
        path, state = _imagenet_file(tmp_path)
        state["layer2.0.downsample.0.weight"] = torch.zeros(128, 32, 1, 1)
        torch.save(state, path)
        with pytest.raises(RuntimeError, match=r"layer2\.0\.downsample\.0\.weight.*\[128, 32"):
            ResNetEncoder(18, weights=str(path))

    def test_missing_and_unexpected_keys_listed(self, tmp_path):
        path, state = _imagenet_file(tmp_path)
        del state["layer4.1.bn2.bias"]
        state["extra.weight"] = torch.zeros(1)
        torch.save(state, path)
        with pytest.raises(RuntimeError, match=str(path)) as err:
            ResNetEncoder(18, weights=str(path))
        assert "layer4.1.bn2.bias" in str(err.value) and "extra.weight" in str(err.value)

    def test_fc_dropped_when_model_has_none(self, tmp_path):
        path, state = _imagenet_file(tmp_path)
        enc = ResNetEncoder(18, keep_fc=False, weights=str(path))
        torch.testing.assert_close(enc.encoder.layer4[1].bn2.bias, state["layer4.1.bn2.bias"])

    def test_state_dict_entry_unwrapped(self, tmp_path):
        _, state = _imagenet_file(tmp_path)
        path = tmp_path / "wrapped.ckpt"
        torch.save({"state_dict": state, "epoch": 3}, path)
        assert load_state_dict_source(path).keys() == state.keys()

    def test_source_errors_name_the_path(self, tmp_path):
        with pytest.raises(FileNotFoundError, match="nope.pth"):
            load_state_dict_source(tmp_path / "nope.pth")
        listed = tmp_path / "list.pth"
        torch.save([torch.zeros(1)], listed)
        with pytest.raises(ValueError, match="list.pth"):
            load_state_dict_source(listed)
        mixed = tmp_path / "mixed.pth"
        torch.save({"a": torch.zeros(1), "height": 192}, mixed)
        with pytest.raises(ValueError, match="mixed.pth.*height"):
            load_state_dict_source(mixed)
        garbage = tmp_path / "garbage.pth"
        garbage.write_text("not a checkpoint")
        with pytest.raises(ValueError, match="garbage.pth"):
            load_state_dict_source(garbage)

    def test_load_matching_non_strict(self):
        lin = torch.nn.Linear(2, 3)
        missing, unexpected = load_matching(
            lin, {"weight": torch.ones(3, 2), "other": torch.zeros(1)}, strict=False
        )
        assert missing == ["bias"] and unexpected == ["other"]
        assert torch.all(lin.weight == 1)
        with pytest.raises(RuntimeError, match="my source.*weight"):
            load_matching(lin, {"weight": torch.ones(2, 2)}, strict=False, what="my source")
