# The compensation study, stage 2 (tools/study_compensation.py): each scheme at the gains
# stage 1 found best for its plant and sensing, on 8 fresh seeds; the observers also with their
# model mismatched against the plant's (true: Fs 0.33, Fc 0.28, σ0 1000, GMS stiffness 25):
# the friction level (Fs and Fc together, as Fc <= Fs must hold) ±20 %, σ0 ×0.5 and ×2.
# σ0's mismatch is the GMS elements' stiffness for the GMS observer (its presliding
# stiffness); each observer ignores the other's key. The tool adds the winners' gains, the
# sensing and the plant to `set`; PI alone runs with the exact row only (it has no model).
# `mismatch` names each row of the group; it is the study's label, not a config key.
set: {duration_s: 60.0, log.can_frames: false}
zip:
  - mismatch: [exact, "Fs, Fc ×1.2", "Fs, Fc ×0.8", "σ0 ×0.5", "σ0 ×2"]
    observer.model.fs: [0.33, 0.396, 0.264, 0.33, 0.33]
    observer.model.fc: [0.28, 0.336, 0.224, 0.28, 0.28]
    observer.model.sigma0: [1000.0, 1000.0, 1000.0, 500.0, 2000.0]
    observer.model.gms.stiffness: [25.0, 25.0, 25.0, 12.5, 50.0]
seeds: 8
