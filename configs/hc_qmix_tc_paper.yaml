# checkpoints/hc_qmix_tc_paper.pt: the shipped recipe before own service and weight averaging
# (its learning rate annealed over 2.4M slots) under the tc scheme, 40 min (Fig. 3b's budget).
base: hc_qmix_tapc_paper.yaml
run:
  scheme: tc
  minutes: 40.0
  seed: 0
  run_dir: runs/hc_qmix_tc_paper
learner:
  gu_head: flat  # the GU actions of tc name no UAV
  lr_anneal_slots: 2400000
  average_from_slots: 0
inputs:
  own_service: false
