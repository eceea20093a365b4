# checkpoints/hc_qmix_fdma_tac_paper.pt: the 30-minute recipe (configs/hc_qmix_tapc_30min.yaml)
# under the fdma_tac scheme, Fig. 3b's scheme order at one equal budget (docs/results.md, "The
# four schemes at one budget").
#   python -m marl.train --config configs/hc_qmix_fdma_tac_paper.yaml
base: hc_qmix_tapc_30min.yaml
run:
  scheme: fdma_tac
  run_dir: runs/hc_qmix_fdma_tac_paper
