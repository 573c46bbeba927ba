# Table II, row 4: GMS plant (4 elements), PI plus a GMS observer (k = 0.25).
duration_s: 500.0
observer: {kind: gms, gain: 0.25}
sim:
  friction: {kind: gms}
