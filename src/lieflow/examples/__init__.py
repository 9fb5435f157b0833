"""The seed's examples as runnable problems (``python -m lieflow.examples.NAME``).

Each module exposes its simulation, ``simulate(t1=..., method=..., h=..., plot=None)``,
and its convergence study, ``study()``; :mod:`.studies` holds what they share and
:mod:`.registry` names them for the ``lieflow`` command line.
"""
