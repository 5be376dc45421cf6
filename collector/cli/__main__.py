"""`python -m forcepool.collector.cli`: the same as `collect`."""

from forcepool.collector.cli import main

main()
