# MAPPO tuned for a CPU budget (docs/results.md, "A library's algorithms"): the MAPPO paper's
# recommendations ("The Surprising Effectiveness of PPO in Cooperative Multi-Agent Games",
# Yu et al., 2022: learning rate 5e-4, GAE lambda 0.95, entropy 0.01, 64-unit ReLU MLPs),
# with ten minibatches of 600 slots and five epochs per 6,000-slot batch (50 steps a batch
# where the paper takes 5-15 on one minibatch: a CPU collects far fewer batches than its
# GPUs) and the team reward unscaled (BenchMARL does not normalize advantages, so a scale
# that brings the returns to order one leaves the entropy bonus in charge).
experiment:
  lr: 0.0005
  on_policy_n_minibatch_iters: 5
  on_policy_minibatch_size: 600
algorithm:
  lmbda: 0.95
  entropy_coef: 0.01
model:
  num_cells: [64, 64]
  activation: ReLU
