# configs/benchmarl/mappo.yaml with recurrent agents: each agent's observation into a GRU of
# 64 units (BenchMARL's `Gru` model), its output through the 64-unit ReLU MLP; the critic an
# MLP on the global state as in mappo.yaml. Sensing is 500 m, so an agent that remembers
# what it saw knows more than its observation; HC-QMIX's agents are recurrent too.
#   python -m experiments.benchmarl --algorithm mappo --config configs/benchmarl/mappo_gru.yaml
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
  gru: 64
