# The largest solver benchmark: 10 UAVs, 30 GUs, 150 slots on the paper area.
num_uavs: 10
num_users: 30
horizon: 150
seed: 0
