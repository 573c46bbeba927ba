"""What a run records and how: the cycle record layout, the shared-memory rings, the recorder
process that writes MCAP and streams to Rerun, and reading MCAP back."""
