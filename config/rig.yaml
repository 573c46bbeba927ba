# The real test-bed: the SRV02-class servo on socketcan can0 at 1 Mbit/s, in real time.
# Bring the bus up first:  ip link set can0 up type can bitrate 1000000
# Gains are for the srv02 plant (volts in, rad/s at the load): open-loop time constant
# J_eq/B ≈ 17 ms, 0.2065 N·m per volt. kp = 0.4, ki = 40 put the closed-loop poles near
# 65 rad/s (well inside what a 1 kHz loop with one sample of delay supports) and keep the
# tracking error of the 0.2 Hz sine near 2 %.
# The friction observer is off: its model must first be identified on this rig (the paper's
# LuGre values describe its normalised example, not this servo).
duration_s: 60.0
rate_hz: 1000.0
clock: realtime
backend: can
plant: {kind: srv02}        # the Table I servo (its data sheet's values): what the model knows

reference:
  kind: sine
  value: 0.0
  amplitude: 2.0
  frequency_hz: 0.2

controller:
  kp: 0.4
  ki: 40.0
  output_limit: 10.0      # volts

observer:
  kind: none

can:
  interface: socketcan
  channel: can0
  bitrate: 1000000
  feedback_timeout_s: 0.0005

encoder:
  counts_per_rev: 4096      # 1024-line quadrature encoder at the load
  # 1.53 rad/s a count a cycle: a tracking loop on the counts, its bandwidth derived from the
  # resolution, the rate and the loop (3x the loop's crossover, capped at 40 Hz at 1 kHz)
  velocity_source: pll

sim:
  # A drive as drives are: its own velocity from a tracking loop on the same coarse counts.
  encoder: {velocity: tracking, tracking_bandwidth_hz: 50.0}
  amplifier: {limit: 10.0}

# Real time by default: what `rtctl bench` shows takes the loop's p99 wake latency from
# ~155 µs to a few µs on a 2-core host. A setting the process lacks the privilege for (not
# root, no CAP_SYS_NICE / CAP_IPC_LOCK, a single CPU) is reported once and skipped.
realtime:
  sched_fifo_priority: 80   # above the kernel's threaded IRQs (50), below watchdogs (99)
  cpus: [1]                 # the loop (and the simulated rig's device thread) on CPU 1
  mlockall: true            # no page faults mid-run
  gc: freeze                # collect at start, then never rescan what exists
  spin_s: 0.0003            # sleep to 300 µs before each deadline, then busy-wait
  switch_interval_s: 0.0002 # a thread holding the GIL gives it up within 200 µs

# rtctl check: the direction check's push. The srv02's friction takes about 1 V to break
# away; 2 V for 0.3 s turns the load about a quarter of a radian.
check:
  command: 2.0              # volts
  duration_s: 0.3
  max_velocity: 3.0         # rad/s at the load
  max_travel: 0.5           # rad
