# The 30-minute recipe with, for the first half of the run, a bonus for the bits of the
# least-served GU (candidate of the issue of the GU the team leaves behind; training only:
# validation and evaluation use the model's reward).
#   python -m marl.train --config configs/hc_qmix_tapc_30min_bonus.yaml
base: hc_qmix_tapc_30min.yaml
run:
  run_dir: runs/hc_qmix_tapc_30min_bonus
learner:
  least_served_bonus: 1.0
  least_served_bonus_slots: 400000
