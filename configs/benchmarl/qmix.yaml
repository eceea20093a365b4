# QMIX tuned for a CPU budget (docs/results.md, "A library's algorithms"): PyMARL's QMIX
# settings ("QMIX: Monotonic Value Function Factorisation", Rashid et al., 2018: learning rate
# 5e-4, exploration from 1.0 to 0.05, a 32-unit mixer) with fewer, larger gradient steps than
# BenchMARL's defaults (100 steps of 2,048 slots per 6,000-slot batch where the defaults take
# 1,000 of 128: the per-step overhead, not the arithmetic, is a CPU's cost) and exploration
# annealed over the first 300,000 slots, as configs/hc_qmix_tapc_30min.yaml does.
#   python -m experiments.benchmarl --algorithm qmix --config configs/benchmarl/qmix.yaml
experiment:
  lr: 0.0005
  off_policy_n_optimizer_steps: 100
  off_policy_train_batch_size: 2048
  exploration_eps_init: 1.0
  exploration_eps_end: 0.05
  exploration_anneal_frames: 300000
algorithm:
  mixing_embed_dim: 32
model:
  num_cells: [64, 64]
  activation: ReLU
