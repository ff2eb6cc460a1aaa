# Co-lift with 3 arms; min_lifters (k) = 2. Change the arm count by changing n_arms.
env:
  task: colift
  n_arms: 3
  min_lifters: 2
  reward: 1.0
  penalty: 0.3
  target_height: 0.10
  max_steps: 25
