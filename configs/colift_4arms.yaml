# Co-lift with 4 arms; min_lifters (k) = 3. Change the arm count by changing n_arms.
env:
  task: colift
  n_arms: 4
  min_lifters: 3
  reward: 1.0
  penalty: 0.3
  target_height: 0.10
  max_steps: 25
