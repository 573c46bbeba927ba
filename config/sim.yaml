# The embedded default: what `rtctl run` does with no arguments. The paper scenario on the
# simulated rig: the normalised `paper` plant with LuGre friction (the paper's values), PI plus
# a LuGre observer, the paper's filtered-noise reference, lockstep at 1 kHz.
# Units: SI; velocities in rad/s at the load; commands in N·m (paper plant) or V (srv02).
duration_s: 60.0
rate_hz: 1000.0
clock: lockstep            # lockstep (virtual time, as fast as the CPU allows) | realtime
backend: sim               # sim (simulated rig on the bus) | can (the real rig)
protocol: testbed          # testbed (config/testbed.dbc) | cia402 (a CiA 402 drive, CANopen)

plant:                     # the plant as the controller knows it (model estimator, observer)
  kind: paper              # paper (J·ω̇ = u − F) | srv02 (Table I DC servo, volts in)
  inertia: 0.63            # J of the paper plant
  srv02: {km: 0.00767, kb: 0.00767, gear: 70.0, j_load: 2.6583e-5, j_motor: 3.87e-7, ra: 2.6,
          amplifier: voltage}  # voltage (V in) | current (a CiA 402 drive in CST: N·m in)

reference:
  kind: filtered-noise     # filtered-noise | constant | sine | steps | levels
  seed: 1
  value: 0.0               # constant level; offset of sine and steps
  amplitude: 0.05          # sine and steps
  frequency_hz: 0.1        # sine
  period_s: 10.0           # steps: time between level changes
  levels: []               # levels: each velocity held for its dwell, in order
  dwell_s: []

controller:
  kind: pi                 # or a class of yours, "package.module:ClassName" (see README)
  kp: 4.0                  # the PI's gains
  ki: 16.0
  output_limit: 10.0       # on the total command (controller + friction compensation)
  params: {}               # handed as it is to your class

observer:
  kind: lugre              # none | lugre | gms
  gain: null               # k, velocity-error injection into the bristle rates; null: 0.25,
                           # lowered to what a slow velocity estimate supports
  model:                   # the observer's friction model (the paper's values)
    fs: 0.33
    fc: 0.28
    vs: 0.01
    sigma0: 1000.0
    sigma1: 20.0
    sigma2: 0.0176
    gms: {elements: 4, stiffness: 25.0, damping: 0.0015, attraction: 0.025, fractions: null}
    fs_negative: null      # Fs and Fc for v < 0 where they differ (null: fs, fc)
    fc_negative: null
    stribeck_exponent: 2.0 # δ in exp(-|v/vs|^δ); 2 is the paper's

can:
  interface: virtual       # python-can interface: virtual (in-process) | socketcan | ...
  channel: rtctl-sim
  bitrate: 1000000
  feedback_timeout_s: 0.0005
  max_bus_load: 1.0        # the cycle's worst-case share of the bitrate, at most (else refused)

cia402:                    # protocol: cia402, the drive as the controller reaches it
  node_id: 1               # the drive's node id; null: a DCF's
  eds: null                # the drive's EDS or DCF; null: rtctl's own (config/cia402/)
  mode: cst                # cyclic synchronous torque
  heartbeat_producer_ms: 100   # the drive's heartbeat (0x1017)
  heartbeat_consumer_ms: 100   # the drive faults when the controller's heartbeat is this late
  controller_node_id: 127      # the controller's heartbeat: 0x700 + this
  controller_heartbeat_ms: 20
  sdo_timeout_s: 0.3
  bootup_timeout_s: 1.0
  rated_torque_mnm: null   # null: the drive's 0x6076 (mN·m, at the motor); a value: written to it
  gear_ratio: 1.0          # motor turns per load turn
  velocity_unit: increments/s  # of 0x606C: increments/s | rpm (the motor's)
  rpdo: [controlword, target_torque]
  tpdos: [[statusword, position, torque], [velocity, error_code]]

encoder:
  counts_per_rev: 1048576  # 2^20: fine enough to be ideal for the paper scenario
  # device (the drive's velocity) | difference (alias position: counts over the drive's
  # sample interval) | pll (a tracking loop) | model (an observer on the plant model)
  velocity_source: device
  estimator:
    bandwidth_hz: null     # null: derived from counts_per_rev, rate_hz and the estimator
    disturbance_ratio: 0.1 # model: the disturbance pole as a share of the bandwidth

sim:
  plant: null              # the true plant; null: the model above (`plant`); a mapping: the
                           # model with what differs, e.g. {inertia: 0.7}
  friction:                # the plant's true friction (the paper's values)
    kind: lugre            # none | stribeck | lugre | gms
    fs: 0.33
    fc: 0.28
    vs: 0.01
    sigma0: 1000.0
    sigma1: 20.0
    sigma2: 0.0176
    gms: {elements: 4, stiffness: 25.0, damping: 0.0015, attraction: 0.025, fractions: null}
    fs_negative: null      # a contact that differs by direction: Fs, Fc for v < 0 (null: fs, fc)
    fc_negative: null
    stribeck_exponent: 2.0 # δ in exp(-|v/vs|^δ); 2 is the paper's
    drift_share: 0.0       # the levels drift (warm-up) to 1 + this times the above ...
    drift_time_s: 600.0    # ... as 1 - exp(-t/this), t from the run's start
  amplifier:
    limit: 10.0            # saturation (ideal for the paper scenario: never reached)
    command_timeout_s: 0.05  # no valid command this long while enabled: amplifier faults
    command_step: 0.0      # the command rounded to this step (0: the DBC's 2e-6), e.g. 0.001 as per mille
    apply_at_sync: false   # a command acts from the next SYNC, as a synchronous (CiA 402) drive's
  encoder:
    counts_per_rev: null   # null: encoder.counts_per_rev
    velocity: ideal        # ideal (true velocity, an idealisation) | difference | tracking
    tracking_bandwidth_hz: 50.0  # the drive's tracking loop, for velocity: tracking
    latency_s: 0.0         # the drive latches the encoder this long before answering
  substeps: 10             # plant integration steps per control period
  wire: auto               # auto (lockstep: sim/wire.py, one thread) | virtual (python-can's, always)
  faults:                  # injected faults, all off; reproducible from seed
    seed: 0
    drop_feedback: 0.0       # share of SYNC answers not sent
    delay_feedback: 0.0      # share of feedback frames held back one cycle (arrive stale)
    duplicate_feedback: 0.0  # share of feedback frames sent twice
    corrupt_feedback: 0.0    # share of feedback frames with one bit flipped
    error_frames: 0.0        # chance per cycle of a CAN error frame
    freeze_encoder_at_s: null  # from then the encoder repeats its last reading
    encoder_jump_at_s: null    # then the count jumps once by encoder_jump_counts
    encoder_jump_counts: 100000
    amplifier_fault_at_s: null # then the amplifier reports an overcurrent fault
    silent_at_s: null          # from then the device sends nothing
    silent_for_s: null         # ... for this long (null: for good), as a stall would
    protocol_version: null     # the drive announces this protocol version (null: the DBC's)
    no_heartbeat: false        # the drive never sends its heartbeat
    watchdog_never_trips: false  # the drive's command watchdog is broken
  cia402:                  # the simulated CiA 402 drive (protocol: cia402)
    eds: null              # its dictionary; null: cia402.eds, or rtctl's own
    node_id: null          # null: cia402.node_id
    rated_torque_mnm: 1000.0  # where its dictionary has no 0x6076
    faults:                # each off; the bus faults of sim.faults act on its TPDOs too
      emcy_at_s: null          # then an EMCY (emcy_code) and the fault it reports
      emcy_code: 8976          # 0x2310, over current
      following_error_at_s: null  # then statusword bit 13 and EMCY 0x8611
      statusword_fault_at_s: null # then a fault in the statusword and 0x603F, no EMCY
      statusword_fault_code: 21569  # 0x5441, enable input
      internal_limit_at_s: null   # then statusword bit 11 (a warning)
      heartbeat_stops_at_s: null  # then the drive's heartbeat stops
      bootup_at_s: null           # then the drive resets itself (boot-up mid-run)
      sdo_abort_index: null       # writes to this object are aborted ...
      sdo_abort_code: 100925505   # ... with this code (0x06040041: cannot be mapped)
      never_answers: false        # the node sends nothing at all
      device_type: null           # 0x1000 in place of its dictionary's
      supported_modes: null       # 0x6502 likewise
      no_heartbeat_consumer: false  # the drive ignores 0x1016 (its watchdog is broken)
  wiring:                  # -1: wired the wrong way round (what `rtctl check` catches)
    encoder_sign: 1
    motor_sign: 1

safety:
  max_lost_feedback: 10    # consecutive cycles without valid feedback before a safe stop
  heartbeat_timeout_s: 0.5 # no servo heartbeat this long: safe stop
  enable_timeout_s: 0.5    # the amplifier must report enabled this soon after the request
  max_velocity: 50.0       # |velocity| beyond this: fault stop
  slew_limit: 0.0          # command slew limit per second; 0: off
  position_window: null    # [min, max] rad, or null
  max_position_step: 0.05  # position step unexplained by the velocity: encoder jump, stop
  frozen_encoder_cycles: 100  # position stuck while the velocity says it moves: stop
  reset_fault_at_start: false # clear an amplifier fault found at start (never mid-run)
  stop_on_following_error: true  # the drive says it cannot follow its target: safe stop
  stop_on_internal_limit: false  # the drive's own limits acting: an event, or a stop

realtime:                  # operating-system settings for clock: realtime; all off unless set
  sched_fifo_priority: 0   # 1..99: SCHED_FIFO at that priority (needs root or CAP_SYS_NICE)
  cpus: null               # CPU affinity, e.g. [1]
  mlockall: false          # lock memory (no page faults mid-run)
  gc: normal               # normal | freeze (collect, then freeze what exists) | disable
  spin_s: 0.0              # busy-wait this long before each deadline (sleep wakes late)
  switch_interval_s: null  # GIL switch interval while running (the sim device is a thread)
  max_consecutive_overruns: 0  # missed deadlines in a row before a safe stop; 0: never
  timer_slack_ns: 1        # the kernel may wake a normal thread this late (its own: 50 µs)

log:
  out: null                # MCAP path; null: runs/rtctl-<time>.mcap
  can_frames: true
  ring_seconds: 4.0
  recorder_nice: 10        # the recorder process yields to the loop on a shared core (0-19)
  rerun: "off"             # off | spawn | connect[:URL] | save:PATH.rrd | serve[:PORT] (Rerun)

check:                     # rtctl check: the bring-up checklist's bounds
  observe_s: 1.0           # listening for heartbeats and timing SYNC round trips
  command: 1.0             # the direction check: this command (N·m or V) ...
  duration_s: 0.5          # ... for this long, stopped early beyond
  max_velocity: 2.0        # ... this velocity, rad/s
  max_travel: 0.5          # ... or this travel, rad
  min_counts: 8            # the encoder must move at least this many counts
  watchdog_timeout_s: 0.05 # the drive must fault this soon after commands stop

identify:                  # rtctl identify: the experiments (limits: the safety section)
  v_min: 0.002             # the velocity staircase, rad/s: lowest level ...
  v_max: 2.0               # ... highest level (the fast levels' spread pins σ2)
  levels: 11               # ... per direction, log-spaced
  settle_s: 1.5            # at each level before averaging
  min_dwell_s: 2.0         # averaging for at least this long ...
  fast_dwell_s: 6.0        # ... the three fastest levels (σ2's line) at least this long ...
  counts_per_level: 40     # ... and until this many encoder counts went by ...
  max_dwell_s: 40.0        # ... but no longer (a coarse encoder's slowest levels)
  kp: 20.0                 # the staircase's PI (stiff, to hold the lowest levels)
  ki: 400.0
  ramp_rate: 0.02          # breakaway: command ramp from rest, per second
  fast_ramp_rate: 0.08     # ... and a faster one each way, fitted with it (0: none)
  ramp_stop_velocity: 0.2  # ... stopped (command zero) beyond this velocity
  breakaway_counts: 1      # ... broken away once moved this many counts
  breakaway_travel: 0.001  # ... and this far (rad): past presliding, into sliding
  sine_share: 0.5          # presliding: a command sine of this share of Fc ...
  sine_frequency_hz: 1.0
  sine_duration_s: 8.0
  slide_frequency_hz: 1.0  # GMS: a velocity sine about vs, sliding one way (attraction) ...
  slide_periods: 5         # ... this many periods after one to settle ...
  slide_counts: 40         # ... run where a period moves this many counts or more
  max_total_s: 600.0       # a plan longer than this is refused before anything moves
  observer_seeds: 2        # the observer check: each value at its interval's ends (0: none)

# Changes at given times, applied at the first cycle at or after t, as `rtctl tune` would
# apply them live (keys tunable online only; each set whole), e.g.
#   - {t: 30.0, set: {observer.kind: lugre}}
#   - {t: 60.0, set: {controller.kp: 8.0}}
schedule: []
