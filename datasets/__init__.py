"""The object catalog, the experience pool, the MCAP trial logs, and everything else that is data only.

- :mod:`forcepool.datasets.catalog`: ``load_catalog``, ``Catalog``, ``CatalogObject`` (built-in ``objects.toml``).
- :mod:`forcepool.datasets.pool`: ``Pool``, ``SessionBuilder``, ``SessionRecord``, ``load_pool_table``.
- :mod:`forcepool.datasets.trial_log`: ``TrialLogWriter``, ``read_trial_log``, ``TrialLog``.

This package imports nothing of forcepool.drivers, forcepool.sim or forcepool.collector. The submodules are not
imported here, so that ``import forcepool.datasets`` stays cheap.
"""
