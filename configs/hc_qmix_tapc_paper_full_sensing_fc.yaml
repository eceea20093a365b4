# The paper's method seeing every entity, checkpoints/hc_qmix_tapc_paper_full_sensing_fc.pt.
base: hc_qmix_tapc_paper_fc.yaml
run:
  scenario: scenarios/paper_full_sensing.yaml
  minutes: 70.0
  run_dir: runs/hc_qmix_tapc_paper_full_sensing_fc
