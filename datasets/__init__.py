"""The object catalog, the experience pool, the MCAP trial logs, and everything else that is data only.

- :mod:`forcepool.datasets.catalog`: ``load_catalog``, ``Catalog``, ``CatalogObject`` (built-in ``objects.toml``).
- :mod:`forcepool.datasets.pool`: ``Pool``, ``SessionBuilder``, ``SessionRecord``, ``pool_lock``.
- :mod:`forcepool.datasets.pool_table`: ``load_pool_table``, the pool as a pandas table.
- :mod:`forcepool.datasets.records`: ``SessionStatus``.
- :mod:`forcepool.datasets.trial_log`: ``TrialLogWriter``, ``read_trial_log``, ``TrialLog``.

This package imports nothing of forcepool.drivers, forcepool.sim or forcepool.collector. The submodules are not
imported here, so that ``import forcepool.datasets`` stays cheap.
"""
