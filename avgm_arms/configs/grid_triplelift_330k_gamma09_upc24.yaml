# Grid triplelift under grid lift's 330k schedule (grid_lift_330k_gamma09_upc24.yaml: gamma 0.9, three updates
# per collected episode, epsilon 1.0 -> 0.05 over 231k) with triplelift's own env (its defaults, the paper's
# Table 2 settings, as grid_triplelift.yaml): an env naming another task replaces lift's whole.
#   avgm-arms train grid_triplelift_330k_gamma09_upc24 [algo=qmix seed=1 env.penalty=0]
extends: grid_lift_330k_gamma09_upc24
env:
  task: grid_triplelift
