# A larger instance for solver benchmarks: 5 UAVs, 10 GUs, 300 slots.
num_uavs: 5
num_users: 10
horizon: 300
seed: 0
