# Random initialisation of every encoder (the synthetic world's default).
resnet18: null
efficientnet_b5_ap: null
