"""Regenerate the rendered frames under docs/ (one per new task):  .venv/bin/python docs/make_renders.py"""

import jax.numpy as jnp
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import cacto_envs
from cacto_envs import functional
from cacto_envs.mujoco_render import render_mjcf
from cacto_envs.render import render_trajectory
from cacto_envs.tasks.manipulator import manipulator_ik

# Car: from the Hard Region (10, 0), heading west (pi) at 3 m/s, turning left at 0.3 rad/s, zero jerk, 10 s.
car = cacto_envs.make_task("CactoDubinsCar-v0")
p = car.default_params()
x0 = jnp.asarray([10.0, 0.0, jnp.pi, 3.0, 0.0, 0.0])
us = jnp.tile(jnp.asarray([0.3, 0.0]), (car.horizon, 1))
xs = functional.rollout(car, p, x0, us)
plt.imsave("docs/render_CactoDubinsCar-v0.png", render_trajectory(car, p, np.asarray(xs)))
print("car end", xs[-1])

# Manipulator: end-effector at Hard-Region point (10, 0) by IK, at rest; 50 steps of constant torque (40, -20, 10) N m.
arm = cacto_envs.make_task("CactoManipulator-v0")
p = arm.default_params()
q0 = manipulator_ik(arm, p, jnp.asarray([[10.0, 0.0]]))[0]
x0 = jnp.concatenate([q0, jnp.zeros(4)])
xs = functional.rollout(arm, p, x0, jnp.tile(jnp.asarray([40.0, -20.0, 10.0]), (50, 1)))
img = render_mjcf(arm, p, xs[-1], trail=np.asarray(xs))
plt.imsave("docs/render_CactoManipulator-v0.png", img)
print("arm q0", q0, "ee start", arm.position(x0, p), "ee end", arm.position(xs[-1], p))

# Reacher: a seeded start state (arm pose and target) of the fixed evaluation set.
from cacto_envs.tasks.reacher import reacher_eval_states

re = cacto_envs.make_task("CactoReacher-v0")
p = re.default_params()
x = reacher_eval_states(re, p, 1)[0]
plt.imsave("docs/render_CactoReacher-v0.png", render_mjcf(re, p, x))
print("reacher x", x, "fingertip", re.fingertip(x, p))
