# The k-of-N matrix game: R = 1 when at least k of N agents cooperate (action 0), -P when 1..k-1 do,
# 0 when none. N = 3, k = 2, 6 actions (1 cooperative, 5 lazy), P = 2: under uniform exploration
# an agent's lazy action is worth more than cooperating (the paper's Eq. 5 with p = 1/6), so individual
# utilities are trapped (expected team reward of cooperating vs a lazy action: -1.08 vs -0.53).
#   avgm-arms train configs/matrix_k2of3.yaml algo=qmix seed=1
algo: avgm
seed: 0
env_steps: 16000
env:
  task: matrix
  n_agents: 3
  min_cooperators: 2
  n_actions: 6
  reward: 1.0
  penalty: 2.0
  episode_limit: 1
train:
  n_envs: 8
  batch_size: 128
  buffer_size: 500
  learning_starts: 32
  epsilon_anneal_steps: 12000
  target_update_interval: 20
  eval_interval: 2000
  eval_episodes: 8
  checkpoint_interval: 16000
