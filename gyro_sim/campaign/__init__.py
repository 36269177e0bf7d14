"""Campaigns of many parameter sets (pure: no DDS, no Dask).

* :mod:`.spec`     -- the campaign file: schema, checks, the points it stands for.
* :mod:`.points`   -- axis values and draws on demand, the size from the axes alone.
* :mod:`.evaluate` -- what a point computes: theory (a batch at a time), a headless
  run of the simulator and the monitor, rows with status and error text.
* :mod:`.store`    -- the results directory: an fsync'd journal and its Parquet table.

``gyro_sweep`` (:mod:`gyro_sim.app.sweep`) runs them on Dask; ``gyro_plot sweep``
draws their maps.
"""
