"""The protocol state machine, the trial and campaign runner, and the `collect` command line."""
