# ImageNet initialisation of each encoder family (spec §6.3; AdaBins A.2), as every number of the
# paper uses: downloaded once into torch's hub cache ($TORCH_HOME/hub/checkpoints) and checked
# against the SHA-256 prefix in the file name. The dataset configs of real data select this file.
# A local copy: weights.resnet18=/path/to/resnet18-f37072fd.pth; from scratch: weights=none.
resnet18: https://download.pytorch.org/models/resnet18-f37072fd.pth
efficientnet_b5_ap: https://github.com/rwightman/pytorch-image-models/releases/download/v0.1-weights/tf_efficientnet_b5_ap-9e82fae8.pth
