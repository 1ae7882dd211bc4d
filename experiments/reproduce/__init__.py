"""Batch reproduction of the spec 3 experiments: trials on Dask, resumable results, report.

``trials`` names and seeds every trial, ``runner`` executes them (Dask or in-process)
and keeps one record per trial, ``results`` turns the records into the Parquet table,
``figures`` and ``report`` draw and write them up, ``workflow`` is the whole run
(``kilotwin.experiments.reproduce()``, which ``kilotwin reproduce`` calls).
"""
