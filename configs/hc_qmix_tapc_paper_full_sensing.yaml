# checkpoints/hc_qmix_tapc_paper_full_sensing.pt: the shipped recipe before own service and
# weight averaging (its learning rate annealed over 2.4M slots), seeing every entity, 40 min.
base: hc_qmix_tapc_paper.yaml
run:
  scenario: scenarios/paper_full_sensing.yaml
  minutes: 40.0
  seed: 0
  run_dir: runs/hc_qmix_tapc_paper_full_sensing
learner:
  lr_anneal_slots: 2400000
  average_from_slots: 0
inputs:
  own_service: false
