# Heavy noise on 50 % of the inputs (spec §5.3): the authors' Gaussian N(0.005, 0.045^2);
# the paper's uniform [0.005, 0.05] with augmentation.noise.distribution=uniform.
noise:
  probability: 0.5
  distribution: gaussian
  low: 0.005
  high: 0.05
  quantize: false
erasing: null
