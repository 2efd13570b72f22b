"""ForkGAN / CycleGAN networks: parameter counts and key layout per the spec, shapes, maths."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from md4all.translation.networks import (
    CycleGenerator,
    DemodulatedConv2d,
    DomainClassifier,
    ForkGenerator,
    MultiscaleDiscriminator,
    NLayerDiscriminator,
    count_parameters,
)


def authors_layout() -> dict[str, tuple[int, ...]]:
    """The state-dict keys and shapes of md4all's released ForkGAN generator (spec B.1, §12.2)."""
    block = (1, 256, 256, 3, 3)
    keys = {"model_enc.1.weight": (1, 64, 3, 7, 7), "model_enc.4.weight": (1, 128, 64, 3, 3),
            "model_enc.7.weight": (1, 256, 128, 3, 3)}
    for prefix, indices in (("model_enc", range(10, 15)), ("model_dec", range(4)),
                            ("model_rec", (1, 3, 4, 5))):
        for i in indices:
            for conv in (1, 5):
                keys[f"{prefix}.{i}.conv_block.{conv}.weight"] = block
    keys.update({"model_dec.6.weight": (1, 128, 256, 3, 3), "model_dec.11.weight": (1, 64, 128, 3, 3),
                 "model_dec.15.weight": (3, 64, 7, 7), "model_dec.15.bias": (3,),
                 "model_rec.8.weight": (1, 128, 256, 3, 3), "model_rec.13.weight": (1, 64, 128, 3, 3),
                 "model_rec.17.weight": (1, 3, 64, 7, 7)})
    return keys


class TestParameterCounts:
    """Spec B.8 (counted on the port's networks)."""

    def test_fork_generator(self) -> None:
        g = ForkGenerator()
        assert count_parameters(g) == 16_469_571
        assert count_parameters(g.model_enc) == 6_276_288
        assert count_parameters(g.model_dec) == 5_096_643
        assert count_parameters(g.model_rec) == 5_096_640
        assert count_parameters(ForkGenerator(norm="instance")) == 16_477_062

    def test_discriminators_and_classifier(self) -> None:
        assert count_parameters(NLayerDiscriminator()) == 2_763_841
        assert count_parameters(MultiscaleDiscriminator(num_scales=3)) == 8_291_523
        assert count_parameters(NLayerDiscriminator(norm="instance")) == 2_764_737
        assert count_parameters(MultiscaleDiscriminator(norm="instance")) == 8_294_211
        assert count_parameters(DomainClassifier()) == 1_032_833

    def test_cyclegan_generator(self) -> None:
        assert count_parameters(CycleGenerator()) == 11_378_179


def test_state_dict_matches_the_authors_layout() -> None:
    state = ForkGenerator().state_dict()
    assert {k: tuple(v.shape) for k, v in state.items()} == authors_layout()


class TestShapes:
    def test_fork_generator_outputs(self) -> None:
        g = ForkGenerator(ngf=8, n_blocks=3).eval()
        feature, rec, fake = g(torch.rand(2, 3, 32, 48) * 2 - 1)
        assert feature.shape == (2, 32, 8, 12)
        assert rec.shape == fake.shape == (2, 3, 32, 48)
        assert rec.abs().max() <= 1 and fake.abs().max() <= 1
        assert torch.equal(g.translate(torch.zeros(1, 3, 16, 16)), g(torch.zeros(1, 3, 16, 16))[2])

    def test_size_must_be_a_multiple_of_4(self) -> None:
        with pytest.raises(ValueError, match="multiples of 4"):
            ForkGenerator(ngf=8, n_blocks=2)(torch.zeros(1, 3, 30, 32))
        with pytest.raises(ValueError, match="multiples of 4"):
            CycleGenerator(ngf=8, n_blocks=1)(torch.zeros(1, 3, 32, 34))

    def test_cycle_generator(self) -> None:
        assert CycleGenerator(ngf=8, n_blocks=2)(torch.zeros(1, 3, 20, 28)).shape == (1, 3, 20, 28)

    def test_multiscale_discriminator_at_the_minimum_size(self) -> None:
        maps = MultiscaleDiscriminator(ndf=8)(torch.zeros(1, 3, 96, 96))
        assert [tuple(m.shape) for m in maps] == [(1, 1, 10, 10), (1, 1, 4, 4), (1, 1, 1, 1)]

    def test_domain_classifier(self) -> None:
        logits = DomainClassifier(ngf=8).train()(torch.zeros(2, 32, 24, 40))
        assert logits.shape == (2, 4)


class TestDemodulatedConv:
    def test_equals_a_plain_conv_with_unit_norm_filters(self) -> None:
        conv = DemodulatedConv2d(3, 4, 3, stride=2, padding=1).double()
        x = torch.randn(2, 3, 9, 9, dtype=torch.float64)
        w = conv.weight[0]
        expected = F.conv2d(x, w / torch.sqrt((w**2).sum(dim=(1, 2, 3), keepdim=True) + 1e-8),
                            stride=2, padding=1)
        torch.testing.assert_close(conv(x), expected)

    def test_filter_scale_does_not_matter(self) -> None:
        conv = DemodulatedConv2d(2, 3, 3, dilation=2).double()
        x = torch.randn(1, 2, 8, 8, dtype=torch.float64)
        before = conv(x)
        with torch.no_grad():
            conv.weight.mul_(7.0)
        torch.testing.assert_close(conv(x), before, rtol=1e-5, atol=1e-9)  # up to the 1e-8 eps


class TestTranslationNoise:
    """Spec Q17: the port's noise is always on; here only in training unless asked for."""

    def test_off_at_inference_by_default(self) -> None:
        g = ForkGenerator(ngf=8, n_blocks=2).eval()
        x = torch.rand(1, 3, 16, 16)
        assert torch.equal(g.translate(x), g.translate(x))
        assert not torch.equal(g.train().translate(x), g.translate(x))

    def test_inference_noise_is_reproducible_per_sample(self) -> None:
        g = ForkGenerator(ngf=8, n_blocks=2).eval()
        g.set_inference_noise(True)
        x = torch.rand(2, 3, 16, 16)
        assert not torch.equal(g.translate(x), g.translate(x))

        def run(batch: torch.Tensor, seeds: list[int]) -> torch.Tensor:
            with g.seeded_noise([torch.Generator().manual_seed(s) for s in seeds]):
                return g.translate(batch)

        both = run(x, [3, 4])
        torch.testing.assert_close(run(x, [3, 4]), both, rtol=0, atol=0)
        torch.testing.assert_close(run(x[1:], [4]), both[1:])  # independent of the batch
        assert not torch.equal(run(x, [5, 4])[0], both[0])
