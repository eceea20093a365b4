# The paper's setting with a sensing range that covers the whole 2 km square (diagonal
# 2828 m): every agent sees every other. Training on it measures the price of partial
# observation against scenarios/paper.yaml (sense_range 500 m).
sense_range: 3000.0
