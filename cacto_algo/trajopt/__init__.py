"""Trajectory optimization for cacto tasks: batched iLQR (with value gradients) and an IPOPT reference.

from cacto_algo import trajopt
sol = trajopt.solve_batch(task, x0s)          # ILQRSolution with a leading batch axis
ref = trajopt.ipopt.solve_ipopt(task, x0)     # the CasADi/IPOPT reference (imported lazily)
"""

from cacto_algo.config import ILQRConfig
from cacto_algo.trajopt.ilqr import ILQRSolution, solve, solve_batch

__all__ = ["ILQRConfig", "ILQRSolution", "solve", "solve_batch"]
