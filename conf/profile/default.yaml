# The profile switches (spec §15): corrected behaviour, except distillation_space, which keeps
# the authors' (README "Known deviations": every quirk and what each profile does).
# profile=official reproduces their code instead, so their checkpoints evaluate to the published
# numbers. Every key can also be set on its own (e.g. profile.intrinsics=first).
name: default
intrinsics: per_sample          # Q1 nuScenes K: per-sample calibration (official: first)
lidar_collision: nearest        # Q16 nuScenes GT pixel collisions: z-buffer (official: last)
teacher_bn_mode: eval           # Q5 DD teacher BatchNorm (official: train)
teacher_normalization: teacher  # Q6 DD teacher normaliser: its own (official: student)
distillation_space: disparity   # Q4 the authors' code; the paper's Eq. 1 is "depth"
mixing_official_order: false    # Q8 equal split (official: rain p=0.5, then night p=0.33)
robotcar_intrinsics_height: cropped  # Q2 RobotCar K row 1 scaled by 320/768 (official: 320/960)
robotcar_filter_full_image: false    # Q13 filter means over the cropped image (official: full)
robotcar_sdk_interpolation: false    # A.9/A.10 interpolated VO, scan k at pose k (official: SDK)
adabins_scalar_max_lr: false         # A.6 OneCycle: encoder at lr/10 (official: scalar max_lr)
adabins_pp_fusion: mean              # A.8 pp of AdaBins rows: mean of 2 depths (official: ramp)
