# The 30-minute recipe with each GU's share of the mean average throughput in the mixer's
# state (candidate of the credit-assignment issue; the agents on board are unchanged).
#   python -m marl.train --config configs/hc_qmix_tapc_30min_shares.yaml
base: hc_qmix_tapc_30min.yaml
run:
  run_dir: runs/hc_qmix_tapc_30min_shares
inputs:
  state_shares: true
