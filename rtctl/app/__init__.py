"""The application: the `rtctl` command, the composition of a run from its config, the backend
registry (the one module that names drivers/ and sim/), the paper study and the benchmark."""
