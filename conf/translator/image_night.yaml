# GAN-free day -> night in image space (md4all.translation.image.ImageNight): darken, cool tint,
# darker sky, a headlight pool, bloom, blur, sensor noise. A quick, clearly weaker stand-in for
# a trained ForkGAN: python -m md4all.translate dataset=nuscenes translator=image_night
kind: image
transform:
  _target_: md4all.translation.image.ImageNight
  _convert_: all
  exposure: 0.12
  gamma: 2.2
  tint: [0.8, 0.9, 1.15]
  sky_gain: 0.35
  headlight: 2.5
  headlight_width: 0.3
  headlight_height: 0.45
  glare: [0.3, 2.0, 0.1, 6.0]
  blur_sigma: 0.5
  shot_noise: 0.003
  read_noise: 0.004
  target: night
