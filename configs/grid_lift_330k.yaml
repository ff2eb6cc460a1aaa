# Grid lift in a third of the paper's budget, the schedule of issue #10's results: 330k env steps,
# epsilon 1.0 -> 0.05 over 231k (70%, as the paper's 700k of 1M), two updates per collected episode
# (16 per 8 episodes) on 16 episodes, a replay of 1000 episodes, a target copy every 200 updates
# (every 100 episodes). configs/grid_lift_fast.yaml is the earlier one-update-per-episode schedule,
# configs/grid_lift_paper.yaml the paper's own. Every algorithm trains with the same schedule.
#   avgm-arms train configs/grid_lift_330k.yaml [algo=qmix seed=1 env.penalty=0]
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
  updates_per_collect: 16  # two updates per collected episode
  learning_starts: 32
  epsilon_anneal_steps: 231000
  target_update_interval: 200
  eval_interval: 5000
  eval_episodes: 16
  checkpoint_interval: 30000
  save_buffer: false
