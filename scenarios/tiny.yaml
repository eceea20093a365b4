# A small scenario for tests: 2 UAVs, 3 GUs, 20 slots in a 600 m square.
num_uavs: 2
num_users: 3
area: 600.0
horizon: 20
seed: 1
