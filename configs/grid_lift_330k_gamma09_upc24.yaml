# Grid lift in a third of the paper's budget, the schedule under which AVGM makes at least 49 (half the
# scripted team's 98.6) on each of 3 seeds at P = 0.3 (issue #10; results/README.md, first section):
# configs/grid_lift_330k.yaml with gamma 0.9 (the paper: 0.99) and three updates per collected episode
# (24 per 8 episodes; the paper's code: one). 330k env steps, epsilon 1.0 -> 0.05 over 231k.
#   avgm-arms train configs/grid_lift_330k_gamma09_upc24.yaml [algo=qmix seed=1]
algo: avgm
seed: 0
env_steps: 330000
env:
  task: grid_lift
  n_agents: 3
  n_cargo: 3
  min_lifters: 2
  map_size: 6
  reward: 1.0
  penalty: 0.3
  view_range: 5
  max_steps: 100
train:
  n_envs: 8
  batch_size: 16
  buffer_size: 1000
  updates_per_collect: 24  # three updates per collected episode
  gamma: 0.9
  learning_starts: 32
  epsilon_anneal_steps: 231000
  target_update_interval: 200
  eval_interval: 5000
  eval_episodes: 16
  checkpoint_interval: 30000
  save_buffer: false
