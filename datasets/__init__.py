"""The object catalog, the experience pool, the MCAP trial logs, and everything else that is data only."""
