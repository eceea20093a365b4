# checkpoints/hc_qmix_fdma_tac_paper.pt: the shipped recipe before own service and weight averaging
# (its learning rate annealed over 2.4M slots) under the fdma_tac scheme, 40 min (Fig. 3b's budget).
base: hc_qmix_tapc_paper.yaml
run:
  scheme: fdma_tac
  minutes: 40.0
  seed: 0
  run_dir: runs/hc_qmix_fdma_tac_paper
learner:
  lr_anneal_slots: 2400000
  average_from_slots: 0
inputs:
  own_service: false
