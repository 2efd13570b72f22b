"""The ``Translation`` LightningModule: ForkGAN or CycleGAN training with manual optimisation.

Domain A is the easy condition (day / day-clear), B the adverse one (night / rain).
``generator_a`` translates A -> B (md4all's ``netG_A``, the day -> adverse model used to make the
training translations), ``generator_b`` B -> A.

ForkGAN (spec B.4, the port / md4all version), per batch:

1. forward: ``(enc_a, rec_a, fake_b) = G_A(real_a)``, ``(enc_fake_b, refine_b, cycle_a) =
   G_B(fake_b)``, ``(enc_b, rec_b, fake_a) = G_B(real_b)``, ``(enc_fake_a, refine_a, cycle_b) =
   G_A(fake_a)``;
2. generator step (all discriminators and the classifier frozen): LSGAN on the six
   discriminators (translation, reconstruction, refined translation; weight ``lambda_gan``),
   ``lambda_cycle`` * L1 cycle, ``lambda_rec`` * L1 reconstruction, ``lambda_perceptual`` *
   channel-mean L1 between the encoder features of an image and of its translation,
   ``lambda_classifier`` * 0.25 * the classifier-fooling BCE (labels flipped), and
   ``lambda_identity`` (0 in ForkGAN);
3. four more steps in turn: translation Ds, reconstruction Ds, refinement Ds (each
   ``0.5 * (MSE(D(real), 1) + MSE(D(pool(fake)), 0))``, fakes from 50-image pools) and the domain
   classifier (0.25 * BCE; label = which generator's encoder produced the feature).

CycleGAN (Zhu et al. 2017): the generator step is LSGAN + ``lambda_cycle`` * cycle +
``lambda_identity * lambda_cycle`` * identity; then one step of the two discriminators.

Every optimiser is Adam(lr, (beta1, beta2), eps) (the port's ForkGAN: eps 1e-4) with a constant
lr for ``n_epochs`` epochs and a linear decay over ``n_epochs_decay`` more; the schedulers step at
the end of each epoch (the port steps at the start, so its last epoch runs at lr 0). Mixed
precision comes from ``trainer.precision=16-mixed`` (the port's AMP, one shared GradScaler).
After every epoch a sample grid of fixed images is written to ``<run>/samples/epochNNNN.png``.
Checkpoints hold networks, optimisers, schedulers and the stage (``STAGE_KEY``); the image pools
are not saved (they refill within the first ``pool_size`` images after a resume). With manual
optimisation Lightning's ``global_step`` counts optimiser steps: 5 per batch for ForkGAN, 2 for
CycleGAN.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F
from lightning.pytorch.utilities import rank_zero_only
from torch import Tensor, nn
from typing_extensions import override

from md4all.translation.losses import (
    ImagePool,
    channel_mean_l1,
    discriminator_loss,
    domain_loss,
    lsgan_loss,
)
from md4all.translation.networks import (
    ARCHITECTURES,
    DomainClassifier,
    MultiscaleDiscriminator,
    build_generator,
    init_weights,
)
from md4all.viz.figures import save_depth_grid

# Discriminator roles: (name, domain it judges, the generated stream it sees).
FORKGAN_ROLES = {
    "translation": (("trans_a", "fake_a"), ("trans_b", "fake_b")),
    "reconstruction": (("rec_a", "rec_a"), ("rec_b", "rec_b")),
    "refinement": (("refine_a", "refine_a"), ("refine_b", "refine_b")),
}
CYCLEGAN_ROLES = {"translation": FORKGAN_ROLES["translation"]}
# The checkpoint entry naming the training stage: "pretrain" or "train" (absent: "train").
STAGE_KEY = "translation_stage"


def linear_decay(n_epochs: int, n_epochs_decay: int) -> Callable[[int], float]:
    """lr factor of 0-based epoch ``e``: 1 for ``e < n_epochs``, then linearly towards 0."""

    def factor(epoch: int) -> float:
        return 1.0 - max(0, epoch + 1 - n_epochs) / float(n_epochs_decay + 1)

    return factor


def to_uint8_image(x: Tensor) -> np.ndarray:
    """``[3,H,W]`` in [-1, 1] -> ``[H,W,3]`` uint8."""
    return ((x.detach().float().clamp(-1, 1) + 1) * 127.5 + 0.5).byte().permute(1, 2, 0).cpu().numpy()


class Translation(L.LightningModule):
    """Unpaired A <-> B translation (ForkGAN or CycleGAN); batches ``{"a": [B,3,H,W], "b": ...}``
    in [-1, 1].

    Args:
        architecture: ``forkgan`` or ``cyclegan``.
        ngf, n_blocks, norm: generator width, residual blocks, norm (``none`` = demodulated convs).
        noise_std: ForkGAN's translation-branch noise during training (spec B.1).
        ndf, disc_layers, disc_scales: PatchGAN width, depth and scales (``ms3``: 3).
        disc_norm: the discriminators' norm (``None``: the generator's ``norm``).
        classifier_layers: ForkGAN's domain-classifier depth (3; needs >= 92 px inputs).
        lambda_*: loss weights (see the module docstring).
        pool_size: image-pool size per generated stream (0: none).
        lr, beta1, beta2, eps: Adam settings of every optimiser.
        n_epochs, n_epochs_decay: constant-lr epochs, then linear-decay epochs.
        preview_every_n_epochs: write a sample grid every this many epochs (0: never).
        target: the condition of domain B (``night``, ``rain``), recorded in checkpoints so
            ``md4all.translate`` names its output folder after it.
    """

    def __init__(
        self,
        architecture: str = "forkgan",
        ngf: int = 64,
        n_blocks: int = 9,
        norm: str = "none",
        noise_std: float = 0.02,
        ndf: int = 64,
        disc_layers: int = 3,
        disc_scales: int = 3,
        disc_norm: str | None = None,
        classifier_layers: int = 3,
        lambda_gan: float = 1.0,
        lambda_cycle: float = 10.0,
        lambda_rec: float = 10.0,
        lambda_perceptual: float = 20.0,
        lambda_classifier: float = 1.0,
        lambda_identity: float = 0.0,
        pool_size: int = 50,
        lr: float = 2e-4,
        beta1: float = 0.5,
        beta2: float = 0.999,
        eps: float = 1e-4,
        n_epochs: int = 100,
        n_epochs_decay: int = 100,
        preview_every_n_epochs: int = 1,
        target: str | None = None,
    ) -> None:
        super().__init__()
        if architecture not in ARCHITECTURES:
            raise ValueError(f"architecture must be one of {ARCHITECTURES}, got {architecture!r}")
        self.save_hyperparameters()
        self.automatic_optimization = False
        self.architecture = architecture
        self.forkgan = architecture == "forkgan"
        gen = {"architecture": architecture, "ngf": ngf, "n_blocks": n_blocks, "norm": norm,
               "noise_std": noise_std}
        self.generator_a = init_weights(build_generator(**gen))
        self.generator_b = init_weights(build_generator(**gen))
        self.roles = FORKGAN_ROLES if self.forkgan else CYCLEGAN_ROLES
        disc_norm = norm if disc_norm is None else disc_norm
        self.discriminators = nn.ModuleDict({
            name: init_weights(MultiscaleDiscriminator(3, ndf, disc_layers, disc_norm, disc_scales))
            for pairs in self.roles.values() for name, _ in pairs
        })
        self.classifier = (init_weights(DomainClassifier(ngf, classifier_layers))
                           if self.forkgan else None)
        self.pools = {stream: ImagePool(pool_size)
                      for pairs in self.roles.values() for _, stream in pairs}
        self.last_losses: dict[str, float] = {}
        self._preview: dict[str, Tensor] | None = None
        self.stage = "train"  # "pretrain" in the pre-training stage, saved as STAGE_KEY

    @override
    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint[STAGE_KEY] = self.stage

    # ----------------------------------------------------------------------------------------
    # Losses
    # ----------------------------------------------------------------------------------------

    def generate(self, real_a: Tensor, real_b: Tensor) -> dict[str, Tensor]:
        """Every generated stream of one batch (see the module docstring), ``[B,3,H,W]`` each."""
        if not self.forkgan:
            fake_b = self.generator_a(real_a)
            fake_a = self.generator_b(real_b)
            return {"fake_b": fake_b, "cycle_a": self.generator_b(fake_b),
                    "fake_a": fake_a, "cycle_b": self.generator_a(fake_a)}
        enc_a, rec_a, fake_b = self.generator_a(real_a)
        enc_fake_b, refine_b, cycle_a = self.generator_b(fake_b)
        enc_b, rec_b, fake_a = self.generator_b(real_b)
        enc_fake_a, refine_a, cycle_b = self.generator_a(fake_a)
        return {"enc_a": enc_a, "rec_a": rec_a, "fake_b": fake_b, "enc_fake_b": enc_fake_b,
                "refine_b": refine_b, "cycle_a": cycle_a, "enc_b": enc_b, "rec_b": rec_b,
                "fake_a": fake_a, "enc_fake_a": enc_fake_a, "refine_a": refine_a,
                "cycle_b": cycle_b}

    def generator_losses(self, real_a: Tensor, real_b: Tensor,
                         out: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """The generator's weighted terms and their sum ``"loss"``; also the unweighted
        ``cycle_l1`` and ``rec_l1`` (monitoring)."""
        hp = self.hparams
        gan = sum(lsgan_loss(self.discriminators[name](out[stream]), True)
                  for pairs in self.roles.values() for name, stream in pairs)
        cycle_l1 = F.l1_loss(out["cycle_a"], real_a) + F.l1_loss(out["cycle_b"], real_b)
        terms = {"gan": hp.lambda_gan * gan, "cycle": hp.lambda_cycle * cycle_l1,
                 "cycle_l1": cycle_l1.detach()}
        if hp.lambda_identity > 0:
            idt_a = self._translation(self.generator_a, real_b)  # G_A(B) should stay B
            idt_b = self._translation(self.generator_b, real_a)
            terms["identity"] = hp.lambda_identity * hp.lambda_cycle * (
                F.l1_loss(idt_a, real_b) + F.l1_loss(idt_b, real_a))
        if self.forkgan:
            rec_l1 = F.l1_loss(out["rec_a"], real_a) + F.l1_loss(out["rec_b"], real_b)
            terms["rec"] = hp.lambda_rec * rec_l1
            terms["rec_l1"] = rec_l1.detach()
            terms["perceptual"] = hp.lambda_perceptual * (
                channel_mean_l1(out["enc_a"], out["enc_fake_b"])
                + channel_mean_l1(out["enc_b"], out["enc_fake_a"]))
            # Fool the classifier: features from G_A's encoder claim B, G_B's claim A.
            assert self.classifier is not None
            fool = (domain_loss(self.classifier(out["enc_a"]), True)
                    + domain_loss(self.classifier(out["enc_fake_a"]), True)
                    + domain_loss(self.classifier(out["enc_b"]), False)
                    + domain_loss(self.classifier(out["enc_fake_b"]), False))
            terms["classifier"] = hp.lambda_classifier * 0.25 * fool
        terms["loss"] = sum(v for k, v in terms.items() if not k.endswith("_l1"))
        return terms

    def discriminator_losses(self, role: str, real_a: Tensor, real_b: Tensor,
                             out: Mapping[str, Tensor]) -> Tensor:
        """Loss of the two discriminators of ``role`` on pooled, detached generated images."""
        real = {"a": real_a, "b": real_b}
        total = torch.zeros((), device=real_a.device)
        for name, stream in self.roles[role]:
            disc = self.discriminators[name]
            fake = self.pools[stream].query(out[stream])
            total = total + discriminator_loss(disc(real[name[-1]]), disc(fake))
        return total

    def classifier_loss(self, out: Mapping[str, Tensor]) -> Tensor:
        """0.25 * BCE: features of G_A's encoder are labelled A, of G_B's encoder B (the port)."""
        assert self.classifier is not None
        return 0.25 * (domain_loss(self.classifier(out["enc_a"].detach()), False)
                       + domain_loss(self.classifier(out["enc_b"].detach()), True)
                       + domain_loss(self.classifier(out["enc_fake_a"].detach()), False)
                       + domain_loss(self.classifier(out["enc_fake_b"].detach()), True))

    @staticmethod
    def _translation(generator: nn.Module, x: Tensor) -> Tensor:
        out = generator(x)
        return out[2] if isinstance(out, tuple) else out

    # ----------------------------------------------------------------------------------------
    # Lightning hooks
    # ----------------------------------------------------------------------------------------

    def optimizer_names(self) -> list[str]:
        """The optimisers in step order: ``generators``, one per discriminator role, ``classifier``."""
        return ["generators", *self.roles, *(["classifier"] if self.forkgan else [])]

    def _parameters_of(self, name: str) -> list[nn.Parameter]:
        if name == "generators":
            return [*self.generator_a.parameters(), *self.generator_b.parameters()]
        if name == "classifier":
            assert self.classifier is not None
            return list(self.classifier.parameters())
        return [p for disc, _ in self.roles[name] for p in self.discriminators[disc].parameters()]

    @override
    def configure_optimizers(self) -> Any:
        hp = self.hparams
        optimizers = [torch.optim.Adam(self._parameters_of(name), lr=hp.lr,
                                       betas=(hp.beta1, hp.beta2), eps=hp.eps)
                      for name in self.optimizer_names()]
        schedulers = [torch.optim.lr_scheduler.LambdaLR(
            opt, linear_decay(hp.n_epochs, hp.n_epochs_decay)) for opt in optimizers]
        return optimizers, schedulers

    def _step(self, optimizer: Any, loss: Tensor) -> None:
        self.toggle_optimizer(optimizer)
        optimizer.zero_grad(set_to_none=True)
        self.manual_backward(loss)
        optimizer.step()
        self.untoggle_optimizer(optimizer)

    @override
    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        real_a, real_b = batch["a"], batch["b"]
        optimizers = dict(zip(self.optimizer_names(), self.optimizers(), strict=True))
        # Generator step: toggling freezes every discriminator and the classifier.
        self.toggle_optimizer(optimizers["generators"])
        out = self.generate(real_a, real_b)
        terms = self.generator_losses(real_a, real_b, out)
        optimizers["generators"].zero_grad(set_to_none=True)
        self.manual_backward(terms["loss"])
        optimizers["generators"].step()
        self.untoggle_optimizer(optimizers["generators"])
        out = {k: v.detach() for k, v in out.items()}
        logs = {f"train/G/{k}": v.detach() for k, v in terms.items()}
        for role in self.roles:
            loss = self.discriminator_losses(role, real_a, real_b, out)
            self._step(optimizers[role], loss)
            logs[f"train/D/{role}"] = loss.detach()
        if self.forkgan:
            loss = self.classifier_loss(out)
            self._step(optimizers["classifier"], loss)
            logs["train/classifier"] = loss.detach()
        self.log_dict(logs, batch_size=real_a.shape[0])
        self.log("train/loss", logs["train/G/loss"], prog_bar=True, batch_size=real_a.shape[0])
        self.last_losses = {k: float(v) for k, v in logs.items()}

    @override
    def on_train_epoch_end(self) -> None:
        schedulers = self.lr_schedulers()
        for scheduler in schedulers if isinstance(schedulers, list) else [schedulers]:
            scheduler.step()
        every = self.hparams.preview_every_n_epochs
        if every and (self.current_epoch + 1) % every == 0:
            self.write_preview()

    # ----------------------------------------------------------------------------------------
    # Sample grids
    # ----------------------------------------------------------------------------------------

    @torch.no_grad()
    def preview_rows(self, images: Mapping[str, Tensor]) -> tuple[list[list[np.ndarray]],
                                                                  list[str], list[str]]:
        """Sample-grid rows for fixed images ``{"a": [n,3,H,W], "b": ...}`` (eval mode, so no
        translation noise): input, translation, reconstruction (ForkGAN), cycle."""
        was_training = self.training
        self.eval()
        try:
            rows, labels = [], []
            for domain, forward, backward in (("a", self.generator_a, self.generator_b),
                                              ("b", self.generator_b, self.generator_a)):
                real = images[domain].to(self.device)
                if self.forkgan:
                    _, rec, fake = forward(real)
                    cycle = backward(fake)[2]
                    streams = [real, fake, rec, cycle]
                else:
                    fake = forward(real)
                    streams = [real, fake, backward(fake)]
                for i in range(real.shape[0]):
                    rows.append([to_uint8_image(s[i]) for s in streams])
                    labels.append(f"{domain.upper()}{i}")
        finally:
            self.train(was_training)
        columns = (["input", "transl.", "recon.", "cycle"] if self.forkgan
                   else ["input", "transl.", "cycle"])
        return rows, labels, columns

    @rank_zero_only
    def write_preview(self) -> Path | None:
        """Write ``<run>/samples/epochNNNN.png`` (kept if it exists, e.g. after a resume)."""
        trainer = getattr(self, "_trainer", None)
        if trainer is None:
            return None
        if self._preview is None:
            get = getattr(trainer.datamodule, "preview", None)
            self._preview = get() if callable(get) else None
        if not self._preview:
            return None
        path = Path(trainer.default_root_dir) / "samples" / f"epoch{self.current_epoch:04d}.png"
        if path.exists():
            return path
        rows, labels, columns = self.preview_rows(self._preview)
        return save_depth_grid(path, rows, row_labels=labels, col_labels=columns)
