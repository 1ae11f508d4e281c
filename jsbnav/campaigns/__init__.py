"""Many flights: Monte Carlo campaigns and scripted regression suites.

- :mod:`.campaign`: tasks, the local pool or Dask, the table, the aggregate, the ROC plots;
- :mod:`.regress`: regression suites, their expectations and JUnit XML.
"""
