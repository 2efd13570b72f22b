# GAN-free day-clear -> day-rain in image space (md4all.translation.image.ImageRain): desaturate,
# flatten, darken, haze, a wet-road mirror below the horizon, blur, droplets and streaks.
# python -m md4all.translate dataset=nuscenes translator=image_rain
kind: image
transform:
  _target_: md4all.translation.image.ImageRain
  _convert_: all
  desaturation: 0.35
  contrast: 0.8
  brightness: 0.85
  haze: 0.2
  haze_color: [0.55, 0.58, 0.63]
  horizon: 0.5
  reflection: 0.3
  blur_sigma: 0.8
  droplets: true
  streaks: 40
  target: rain
