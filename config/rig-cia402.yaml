# The test-bed on a CiA 402 drive (an EPOS4, a Nanotec, ...) in cyclic synchronous torque:
# layered on rig.yaml, whose bus, real-time settings, encoder and reference it keeps.
#   rtctl check --config config/rig.yaml --config config/rig-cia402.yaml
#   rtctl run   --config config/rig.yaml --config config/rig-cia402.yaml
# Rehearsed on the simulated drive: add --set backend=sim --set can.interface=virtual.
protocol: cia402

# The drive's current loop takes a torque: the srv02 on a current amplifier (the command N·m
# at the load, no back-EMF damping), what the model estimator and identify assume.
plant: {kind: srv02, srv02: {amplifier: current}}

# rig.yaml's closed-loop poles (near 65 rad/s, damping 0.77) on the torque-driven plant: the
# voltage loop's kp·b + B (B the back-EMF's 0.111 N·m·s/rad, which a current loop removes)
# and ki·b, b = 0.2065 N·m per volt.
controller:
  kp: 0.19
  ki: 8.26
  output_limit: 1.6         # N·m at the load, within the drive's max torque below

cia402:
  node_id: 1
  eds: null                 # the drive's EDS or DCF from its vendor; null: rtctl's own
  rated_torque_mnm: 8       # the motor's (Km 7.67 mN·m/A × 1 A), written to 0x6076
  gear_ratio: 70            # one per mille: 8 µN·m at the motor, 0.56 mN·m at the load
  velocity_unit: increments/s

sim:
  amplifier: {limit: 1.68}  # the simulated drive's max torque at the load (0x6072 3000 ‰)

check:
  command: 0.36             # N·m at the load: past the breakaway (the simulated 0.33), short of a runaway
