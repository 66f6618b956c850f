"""The base of every task whose cost looks at a 2-D point in the CACTO obstacle field.

The point masses, the Dubins car and the manipulator share everything but their dynamics, their state layout and
the point ``position(x)`` the cost looks at (the mass, the car, the end-effector). This class holds the shared
hooks once: the navigation cost of costs.py, obstacle feasibility and the box control bounds.
"""

from __future__ import annotations

import dataclasses

from cacto_envs import costs
from cacto_envs.task import Task


@dataclasses.dataclass(frozen=True)
class NavigationTask(Task):
    """A Task whose params carry ``cost: costs.NavigationCost`` and ``u_max: [m]``, and which implements
    :meth:`position` (and dynamics, start distribution, defaults).

    Hooks given here:
      running_cost  = costs.navigation_running_cost(position(x), u, u_max, cost)
      terminal_cost = costs.navigation_state_cost(position(x), cost)
      is_feasible   = position(x) outside every ellipse
      control_bounds = (-u_max, u_max)
    """

    navigation = True

    def running_cost(self, x, u, params):
        return costs.navigation_running_cost(self.position(x, params), u, params.u_max, params.cost)

    def terminal_cost(self, x, params):
        return costs.navigation_state_cost(self.position(x, params), params.cost)

    def is_feasible(self, x, params):
        c = params.cost
        return costs.outside_obstacles(self.position(x, params), c.obstacle_centers, c.obstacle_axes)

    def control_bounds(self, params):
        return -params.u_max, params.u_max

    def rest_state_at(self, p, key, params):
        """A state at rest (zero velocities, t = 0) whose :meth:`position` is the 2-D point p.

        The evaluation protocol's start states (the Hard Region grid) are built with it. Components the grid does
        not fix (the car's heading) are drawn with ``key``. Subclasses implement it.
        """
        raise NotImplementedError(f"{type(self).__name__} does not implement rest_state_at")
