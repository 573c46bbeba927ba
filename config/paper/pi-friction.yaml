# Table II, row 2: PI control of the paper plant with LuGre friction, no compensation.
duration_s: 500.0
observer: {kind: none}
sim:
  friction: {kind: lugre}
