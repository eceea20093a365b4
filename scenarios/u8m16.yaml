# A larger instance for solver benchmarks: 8 UAVs, 16 GUs, 150 slots on the paper area.
num_uavs: 8
num_users: 16
horizon: 150
seed: 0
