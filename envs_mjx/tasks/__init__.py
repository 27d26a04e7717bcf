"""One module per robot; importing this package registers every task."""
# Each module below calls `envs_mjx.register(...)` at import.
