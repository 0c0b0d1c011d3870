"""``wmrlab sweep``: many runs of a scenario over a grid of values and seeds, on Dask.

- :mod:`wmrlab.experiments.studies.sweep.spec`: the sweep file, scenario overrides by dotted path,
  the runs it expands to and their ids (no Dask).
- :mod:`wmrlab.experiments.studies.sweep.engine`: the task a Dask worker runs (a batch of seeds of
  one configuration -> result rows) and the client side that submits, collects and records them.
- :mod:`wmrlab.experiments.studies.sweep.results`: the results folder (part files written as runs
  complete, ``results.parquet``), what a resumed sweep skips.
- :mod:`wmrlab.experiments.studies.sweep.summary`: ``summary.md`` and ``plots/*.png``.

Only :mod:`~wmrlab.experiments.studies.sweep.engine` imports ``dask``; ``wmrlab run`` imports none
of this.
"""
