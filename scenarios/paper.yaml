# The paper's setting: Table 2 and Section 6.1 (SPEC.md defaults), written out in full.
num_uavs: 4
num_users: 5
area: 2000.0          # m, square [0, area]^2
height: 100.0         # m
speed: 10.0           # m/s
slot: 10.0            # s
horizon: 150          # slots
min_distance: 5.0     # m
bandwidth: 10.0e+6    # Hz
rho0_db: -50.0        # dB at 1 m
noise_dbm_hz: -169.0  # dBm/Hz
p_max: 0.2            # W
power_levels: 5
sense_range: 500.0    # m
reward_scale: 1.0e-9 # reward in Gbit
collision_penalty: -1.0
seed: 0
hover_action: false
