"""Control laws as pure functions of robot terms and signals, registered by name.

* ``"npd"``: the paper's nP+D law, eq. (7), :mod:`bilateral.controllers.npd`;
* ``"pd"``: the classical task-space P+D law with gravity compensation and the same
  sub-task term, ``tau = -Theta - J^T K_p e - Sigma phi`` -- eq. (7) with a linear ``P``,
  evaluated by the same function (:func:`bilateral.controllers.npd.npd_torque`, shaping code 2);
* ``"wave"``, ``"tdpa"``, ``"pd-joint"``: the field's baselines (wave variables, the time-domain
  passivity approach, joint-space P+d), :mod:`bilateral.controllers.baselines`.
"""

CONTROLLERS = {"npd": "bilateral.controllers.npd", "pd": "bilateral.controllers.npd",
               "wave": "bilateral.controllers.baselines", "tdpa": "bilateral.controllers.baselines",
               "pd-joint": "bilateral.controllers.baselines"}
