# Co-lift, beam layout: 12 arms on both sides of a long beam; min_lifters (k) = 6, spread along it
# (every other arm works; k bunched at one end tilt it). view_radius left out: the beam's default
# (2.5 handle pitches, 0.12 m: an arm on its handle sees the 2 nearest pads either side).
env:
  task: colift
  layout: beam
  n_arms: 12
  min_lifters: 6
  reward: 1.0
  penalty: 0.3
  target_height: 0.10
  max_steps: 25

# Training (avgm-arms train configs/colift_beam_12arms.yaml [algo=qmix seed=1 ...]): the settings of
# configs/colift_4arms.yaml; not tuned for the beam yet.
algo: avgm
seed: 0
env_steps: 16000
train:
  n_envs: 4
  env_workers: auto  # one env process per core (at most n_envs): the physics and the Python of the steps on every core
  batch_size: 32
  buffer_size: 2000
  updates_per_collect: 4
  gamma: 0.9
  epsilon_anneal_steps: 8000
  target_update_interval: 50
  eval_interval: 2000
  eval_episodes: 16
  checkpoint_interval: 4000
