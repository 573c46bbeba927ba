# Table II, row 3: LuGre plant, PI plus a LuGre observer (k = 0.25).
duration_s: 500.0
observer: {kind: lugre, gain: 0.25}
sim:
  friction: {kind: lugre}
