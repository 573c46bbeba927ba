"""Where friction bites: the regimes a run's tracking is judged in, besides overall. Kept in a
module of their own (no imports) so that offline analysis can share them with the loop
without importing the control core."""

# Near zero velocity: |reference| below the Stribeck velocity of the paper's model, where
# friction changes fastest with velocity (and where compensation earns its keep).
NEAR_ZERO_RAD_S = 0.01

# Around reversals: within this long of a sign change of the reference.
REVERSAL_WINDOW_S = 0.25
