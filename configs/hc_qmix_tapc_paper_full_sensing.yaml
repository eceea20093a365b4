# checkpoints/hc_qmix_tapc_paper_full_sensing.pt: the 30-minute recipe seeing every entity
# (scenarios/paper_full_sensing.yaml), 45 minutes of one CPU thread: its learning rate's fall
# and the weight average placed within the ~1.2M slots such a run collects (exploration as in
# 30 minutes: nothing is out of sight to find). Seed 2 of three, chosen on seeds 2000-2299.
#   python -m marl.train --config configs/hc_qmix_tapc_paper_full_sensing.yaml
base: hc_qmix_tapc_30min.yaml
run:
  scenario: scenarios/paper_full_sensing.yaml
  minutes: 45.0
  seed: 2
  run_dir: runs/hc_qmix_tapc_paper_full_sensing
learner:
  lr_anneal_slots: 1200000
  average_from_slots: 900000
