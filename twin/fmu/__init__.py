"""The FMU adapter (FMI 2.0 co-simulation, PythonFMU) over the plain-Python twin.

``session.TwinSession`` owns a Trial and does the work; ``slave.Kilotwin`` is the
thin Fmi2Slave that delegates to it; ``build.export_fmu`` packs it; docs/fmu.md.
"""
