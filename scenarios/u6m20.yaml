# A new user's scale for solver benchmarks: 6 UAVs, 20 GUs, 150 slots on the paper area.
num_uavs: 6
num_users: 20
horizon: 150
seed: 0
