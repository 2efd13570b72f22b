"""md4all.translation: day -> adverse image translation (spec Part B, paper §4 and appendix).

md4all trains on easy (day / day-clear) frames whose depth-net input is, with probability x,
swapped for a translated night or rain version stored at ``<dataroot>/translated/<condition>/``.
This package makes those translations:

- :mod:`.networks` — ForkGAN's fork generator (authors' state-dict layout), CycleGAN's ResNet
  generator, PatchGAN / multi-scale discriminators, the domain classifier;
- :mod:`.module` — ``Translation``, the LightningModule training either (manual optimisation);
- :mod:`.data` — two unpaired image folders;
- :mod:`.translators` — the ``Translator`` interface, ``GeneratorTranslator`` and loading of our
  checkpoints, exported generators and the authors' released ForkGAN weights;
- :mod:`.image` — GAN-free image-space night and rain translators;
- :mod:`.batch` — translating a whole dataset split (resumable, atomic, with a manifest).

Entry points::

    python -m md4all.translation.train translate.domain_a=DAY translate.domain_b=NIGHT \\
        translate.target=night [translator=cyclegan]
    python -m md4all.translate dataset=nuscenes translate.checkpoint=<run or authors' folder>
    python -m md4all.translate dataset=robotcar translator=image_night
"""

from md4all.translation.image import ImageNight, ImageRain
from md4all.translation.module import Translation
from md4all.translation.networks import (
    CycleGenerator,
    DomainClassifier,
    ForkGenerator,
    MultiscaleDiscriminator,
    NLayerDiscriminator,
    build_generator,
)
from md4all.translation.translators import (
    GeneratorTranslator,
    Translator,
    export_generator,
    load_generator,
)

__all__ = [
    "CycleGenerator",
    "DomainClassifier",
    "ForkGenerator",
    "GeneratorTranslator",
    "ImageNight",
    "ImageRain",
    "MultiscaleDiscriminator",
    "NLayerDiscriminator",
    "Translation",
    "Translator",
    "build_generator",
    "export_generator",
    "load_generator",
]
