# md4all's condition mixing (AD/DD): the depth net sees a translated input with probability x,
# split equally among the conditions (x: null -> |C|/(|C|+1)). No conditions = the baseline.
conditions: []
x: null
on_missing: error      # or skip: keep the easy input and count a warning
sequential: null       # explicit sequential draws, e.g. {rain: 0.5, night: 0.33}
official_order: ${profile.mixing_official_order}  # Q8: night+rain as the authors' code mixes them
translate_pose: false  # ablation A6: the pose net sees the translated frames too
translate_targets: false  # ablations A2/A6/A7: losses on the translated frames (not md4all)
