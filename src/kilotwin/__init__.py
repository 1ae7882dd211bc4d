"""kilotwin: a digital twin of the Kilobot Soft Robot.

The four parts are the subpackages ``kilotwin.models`` (MJCF models),
``kilotwin.twin`` (co-simulation), ``kilotwin.controllers`` and
``kilotwin.analysis``.
"""

__version__ = "0.1.0"
