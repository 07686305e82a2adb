"""Closed-loop control (report Sections 6-8): the plant, control laws, torque resolvers and
the simulation that runs them together.

* :mod:`.plant`: the true robot (the model plus a payload the controller does not know),
  friction, torque saturation, sensor noise, and its fixed-step integration;
* :mod:`.laws`: control laws, each a desired joint acceleration and the model it
  compensates with (inverse dynamics, robust, adaptive);
* :mod:`.resolvers`: torque resolvers, the closed form ``u = B y + n + tau`` or a QP, and
  :mod:`.mpc`, the horizon MPC;
* :mod:`.sim`: :func:`~.sim.simulate`, the closed loop in one CasADi graph.
"""

from . import mpc  # noqa: E402, F401 (registers the MPC after the closed form and the QP, whoever imports first)
