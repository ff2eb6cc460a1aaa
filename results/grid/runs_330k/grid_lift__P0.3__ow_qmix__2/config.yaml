algo: ow_qmix
seed: 2
env_steps: 330000
env:
  map_size: 6
  reward: 1.0
  penalty: 0.3
  view_range: 5
  max_neighbours: 3
  max_steps: 100
  seed: null
  n_agents: 3
  n_cargo: 3
  min_lifters: 2
  task: grid_lift
train:
  n_envs: 8
  batch_size: 16
  buffer_size: 1000
  updates_per_collect: 8
  learning_starts: 32
  lr: 0.0005
  optimizer: rmsprop
  rmsprop_alpha: 0.99
  optim_eps: 1.0e-05
  gamma: 0.99
  epsilon_start: 1.0
  epsilon_finish: 0.05
  epsilon_anneal_steps: 165000
  target_update_interval: 200
  grad_norm_clip: 10.0
  double_q: true
  eval_interval: 5000
  eval_episodes: 16
  checkpoint_interval: 30000
  save_buffer: false
  record_every: 0
  progress: false
  torch_threads: 1
model:
  hidden: 64
  rnn: false
  agent_id: false
  mixer_embed: 32
  hypernet_embed: 64
avgm:
  credit: greedy
  z_dim: 32
  neighbours: visible
  max_neighbours: 4
  encoder_embed: 32
  target_z: replayed
  policy_actions: taken
  z_search: candidates
  z_star: value
  sample_z: false
  alone_td: team
  coll_td: false
  encoder_target: sum
  critic_trains_encoder: false
  z_usage_decay: 0.99
  z_min_usage: 0.001
wqmix:
  alpha: 0.1
  central_embed: 256
  central_loss: 1.0
qplex:
  n_heads: 4
