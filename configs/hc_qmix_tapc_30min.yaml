# The shipped recipe's schedules fitted to 30 minutes of one CPU thread: 32 episodes per
# collection (the per-slot cost of acting is shared by 4x the episodes) with 16 updates each
# (the shipped recipe's updates per episode), exploration, the learning rate's fall and the
# weight average placed within the ~0.8M slots such a run collects.
#   python -m marl.train --config configs/hc_qmix_tapc_30min.yaml
base: hc_qmix_tapc_paper.yaml
run:
  minutes: 30.0
  num_envs: 32
  run_dir: runs/hc_qmix_tapc_30min
learner:
  updates_per_collection: 16
  epsilon_anneal_slots: 300000
  lr_anneal_slots: 800000
  average_from_slots: 600000
