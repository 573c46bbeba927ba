# The real test-bed: the SRV02-class servo on socketcan can0 at 1 Mbit/s, in real time.
# Bring the bus up first:  ip link set can0 up type can bitrate 1000000
# Gains are for the srv02 plant (volts in, rad/s at the load): open-loop time constant
# J_eq/B ≈ 17 ms, 0.2065 N·m per volt; PI places the closed loop near 60 rad/s.
duration_s: 60.0
rate_hz: 1000.0
clock: realtime
backend: can

reference:
  kind: sine
  value: 0.0
  amplitude: 2.0
  frequency_hz: 0.2

controller:
  kp: 0.5
  ki: 10.0
  output_limit: 10.0      # volts

observer:
  kind: lugre
  gain: 0.25

can:
  interface: socketcan
  channel: can0
  bitrate: 1000000
  feedback_timeout_s: 0.0005

encoder:
  counts_per_rev: 4096      # 1024-line quadrature encoder at the load
  velocity_source: device

sim:
  plant: {kind: srv02}
  amplifier: {limit: 10.0}
