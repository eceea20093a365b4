# checkpoints/hc_qmix_tc_paper.pt: the 30-minute recipe (configs/hc_qmix_tapc_30min.yaml)
# under the tc scheme, Fig. 3b's scheme order at one equal budget (docs/results.md, "The
# four schemes at one budget").
#   python -m marl.train --config configs/hc_qmix_tc_paper.yaml
base: hc_qmix_tapc_30min.yaml
run:
  scheme: tc
  run_dir: runs/hc_qmix_tc_paper
learner:
  gu_head: flat  # the GU actions of tc name no UAV
