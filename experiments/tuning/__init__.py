"""``kilotwin tune``: Optuna over the rule controller's thresholds (or a C program's
preprocessor constants, ``defines`` and ``program``), trials on Dask.

``space`` bounds every tuned field by what the analysis allows, ``objective`` runs and
scores twin trials, ``study`` drives the ask-and-tell loop over the reproduce runner's
cluster, ``report`` writes the best set, the figures and ``report.md``, ``workflow`` is
the whole run (``kilotwin.experiments.tune()``, which src/kilotwin/cli/tune.py calls).
"""
