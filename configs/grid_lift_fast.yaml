# Grid lift with the schedule of the earlier results (a third of the paper's budget): 330k env steps,
# epsilon 1.0 -> 0.05 over the first half, one update per collected episode on 16 episodes, a
# replay of 1000 episodes, a target copy every 200 updates. The paper's own schedule is
# configs/grid_lift_paper.yaml; configs/grid_lift_330k.yaml adds a second update per episode.
#   avgm-arms train configs/grid_lift_fast.yaml [algo=qmix seed=1 env.penalty=0]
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
  updates_per_collect: 8  # one update per collected episode
  learning_starts: 32
  epsilon_anneal_steps: 165000
  target_update_interval: 200
  eval_interval: 5000
  eval_episodes: 16
  checkpoint_interval: 30000
  save_buffer: false
