# The shipped policy, checkpoints/hc_qmix_tapc_paper.pt: HC-QMIX, TAPC, 500 m sensing, the
# entity agent (docs/marl.md gives every setting's reason). Settings not named here are the
# defaults of marl/config.py (the paper's Section 6.1 and PyMARL's).
#   python -m marl.train --config configs/hc_qmix_tapc_paper.yaml
run:
  scenario: scenarios/paper.yaml
  algo: hc_qmix
  scheme: tapc
  minutes: 180.0
  seed: 1
  threads: 1
  eval_every_episodes: 200
  eval_episodes: 50
  run_dir: runs/hc_qmix_tapc_paper
learner:
  hidden: 64
  agent: entity
  gu_head: per_uav
  uav_head: toward
  token_relations: true
  epsilon_anneal_slots: 500000
  td_lambda: 0.6
  updates_per_collection: 4
  chunk_slots: 40
  burn_in_slots: 10
  lr_anneal_slots: 1200000
  average_from_slots: 2000000
inputs:
  time: true
  last_action: true
  memory: true
  forecast: true
  uav_memory: true
  coverage: true
  own_service: true
  relative_scale: sense
