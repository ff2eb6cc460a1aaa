# Grid lift, the trainer settings of the 60k-step grid sweeps (results/grid/runs, runs_s3; formerly
# tools/grid_sweep.py's defaults): configs/grid_lift_fast.yaml at 60k env steps, epsilon annealed over
# the first half. Both penalties, every baseline, three seeds:
#   avgm-arms sweep configs/grid_lift_60k.yaml env.penalty=0.3 --algos avgm vdn qmix ow_qmix qplex --out results/grid/P0.3
#   avgm-arms sweep configs/grid_lift_60k.yaml env.penalty=0 --algos avgm vdn qmix ow_qmix qplex --out results/grid/P0
algo: avgm
seed: 0
env_steps: 60000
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
  updates_per_collect: 8  # one update per collected episode
  learning_starts: 32
  epsilon_anneal_steps: 30000
  target_update_interval: 200
  eval_interval: 5000
  eval_episodes: 16
  checkpoint_interval: 30000
  save_buffer: false
