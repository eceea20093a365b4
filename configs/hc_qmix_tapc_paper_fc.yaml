# The paper's method, checkpoints/hc_qmix_tapc_paper_fc.pt: HC-QMIX with the paper's FC ->
# GRU -> FC agent on its own observation and t/T. experiments.curves and experiments.sweep
# train every algorithm and scheme with it.
#   python -m marl.train --config configs/hc_qmix_tapc_paper_fc.yaml
run:
  scenario: scenarios/paper.yaml
  algo: hc_qmix
  scheme: tapc
  minutes: 180.0
  threads: 1
  run_dir: runs/hc_qmix_tapc_paper_fc
learner:
  hidden: 64
  td_lambda: 0.6
  updates_per_collection: 4
inputs:
  time: true
