# The compensation study, stage 1 (tools/study_compensation.py runs it; `rtctl sweep` can run
# it alone): each scheme's gains on each sensing, the observer's model exact.
#   schemes:  PI alone, and PI + the observer matching the plant (LuGre plant: LuGre; GMS
#             plant: GMS), each observer at seven gains k (a coarse encoder's noise
#             wants k well below the paper's; a fine one, above);
#   gains:    kp with ki = kp² (the paper's P = 4, I = 16 and stiffer: both PI zeros at kp/2),
#   sensing:  the drive reporting the true velocity (ideal), 65 536 and 4 096 counts/rev with
#             the best estimator (model) at its defaults.
# Seeds 101-102 are tuning seeds only; stage 2 judges the winners on other seeds.
set: {duration_s: 40.0, log.can_frames: false}
zip:
  - controller.kp: [4.0, 8.0, 16.0, 32.0, 64.0]
    controller.ki: [16.0, 64.0, 256.0, 1024.0, 4096.0]
  - encoder.counts_per_rev: [1048576, 65536, 4096]
    encoder.velocity_source: [device, model, model]
  - sim.friction.kind: [lugre, lugre, lugre, lugre, lugre, lugre, lugre, lugre,
                        gms, gms, gms, gms, gms, gms, gms, gms]
    observer.kind: [none, lugre, lugre, lugre, lugre, lugre, lugre, lugre,
                    none, gms, gms, gms, gms, gms, gms, gms]
    observer.gain: [0.25, 0.02, 0.05, 0.1, 0.25, 1.0, 4.0, 16.0,
                    0.25, 0.02, 0.05, 0.1, 0.25, 1.0, 4.0, 16.0]
seeds: [101, 102]
