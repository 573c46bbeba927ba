# Table II, row 1: PI control of the paper plant without friction.
duration_s: 500.0
observer: {kind: none}
sim:
  friction: {kind: none}
