"""The studies and simulations that the examples expose, by their command-line names.

``lieflow convergence PROBLEM`` runs ``STUDIES[PROBLEM]()`` (a
:class:`lieflow.examples.studies.Study`); ``lieflow simulate EXAMPLE`` calls
``SIMULATIONS[EXAMPLE](t1=..., method=..., h=..., plot=...)`` with the options given
(``spacecraft``: :func:`lieflow.examples.spacecraft.command`, its ``simulate`` on S^3;
``imu``: :func:`lieflow.examples.imu.command`, ``h`` the IMU's sample interval, and with
``plot=FILE`` the summary also goes to ``FILE`` with the suffixes ``.csv`` and ``.json``);
``lieflow simulate EXAMPLE --monte-carlo N`` runs ``MONTE_CARLO[EXAMPLE](N, ...)``.
"""

from __future__ import annotations

from . import dispersion
from . import (example23, free_rigid_body, heavy_top, imu, multirotor, pendulum, pendulum2,
               rigid_body, spacecraft, suav)

#: ``{name: study}``: each ``study()`` returns a :class:`lieflow.examples.studies.Study`.
STUDIES = {"example23": example23.study, "pendulum": pendulum.study,
           "rigid-body": rigid_body.study, "multirotor": multirotor.study, "suav": suav.study,
           "pendulum2": pendulum2.study, "heavy-top": heavy_top.study,
           "free-rigid-body": free_rigid_body.study, "spacecraft": spacecraft.study}

#: ``{name: simulate}``: each prints its summary and, with ``plot=FILE``, draws its figure.
SIMULATIONS = {"multirotor": multirotor.simulate, "suav": suav.simulate,
               "pendulum": pendulum.simulate, "rigid-body": rigid_body.simulate,
               "pendulum2": pendulum2.simulate, "heavy-top": heavy_top.simulate,
               "free-rigid-body": free_rigid_body.simulate, "spacecraft": spacecraft.command,
               "imu": imu.command}

#: ``{name: study}``: ``lieflow simulate NAME --monte-carlo N`` calls ``study(N, out=...,
#: seed=..., scheduler=..., workers=..., t1=..., h=..., method=...)``.
MONTE_CARLO = {"multirotor": dispersion.study}
