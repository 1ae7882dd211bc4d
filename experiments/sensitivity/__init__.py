"""``kilotwin sensitivity``: the lattice's pace against the sourced parameter ranges.

``ranges`` is the table of sourced ranges (issue 15), ``study`` runs the one-at-a-time
sweep and the strongest parameters combined (records per trial, resumable, on the
reproduce runner's backends), ``report`` writes the table and the tornado figure,
``workflow`` is the whole run (``kilotwin.experiments.sensitivity()``).
"""
