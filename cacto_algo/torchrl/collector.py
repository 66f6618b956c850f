"""A trajectory-optimization collector: CACTO's TO phase as an iterable of TensorDicts, like TorchRL's collectors.

    collector = TrajOptCollector("CactoPointMass-v0", policy, config, std_critic=std, seed=0)
    for data in collector:            # one TO phase per item
        replay_buffer.extend(data)    # a torchrl.data.ReplayBuffer over a LazyTensorStorage
        ...                           # update phase

Each item is one TO phase (docs/algorithm.md, steps 1 and 2): ``cacto_algo.phase.to_phase``, the JAX loop's own
phase, with the torch networks as its actor and std-critic:
  1. start states: N = ``config.to_problems`` uniform ones in the first phase, then N' = ``config.problems_at(i)``,
     uniform or (``config.start_sampling == "biased"``, which needs ``std_critic``) the N' highest-variance of
     ``oversampling`` N' feasible candidates, scored by the torch std-critic; with ``config.start_source ==
     "actor"`` the candidates are the states the policy's rollouts (below) visit;
  2. warm starts: the naive warm start in the first phase (``task.naive_controls``), then the policy's closed-loop
     rollout (``cacto_algo.evaluate.policy_rollout`` of the policy as a host callable): obs_k = observation(x_k),
     a_k = clip(policy(obs_k), -1, 1), u_k = action_to_control(a_k), x_{k+1} = dynamics(x_k, u_k);
  3. one batched iLQR solve (``cacto_algo.trajopt.solve_batch``) with the calibrated budget of the warm start;
     with ``config.to_explore`` > 0 (in the first phase only if ``config.to_explore_first``), also from
     random-prefix warm starts, keeping the best per start state; unsuccessful solves are dropped;
  4. the TD(n) samples of every kept solution (``cacto_algo.buffer.td_targets``) as a TensorDict of batch size
     [S] with the keys of ``cacto_algo.torchrl.losses`` (state, observation, observation_jacobian, cost_to_go,
     bootstrap_observation, bootstrap_state, done, value_gradient, terminal), float32 on ``device``.
A phase whose every solve failed yields an empty TensorDict (batch size [0]; a TorchRL ReplayBuffer refuses to
extend by it, so skip it). ``last_result`` is the latest phase's ``cacto_algo.phase.Phase``; ``last_phase`` its
metrics fields (batch, budget, success and capped rates, sampling, seconds) with the phase index and the kept
count.

Randomness: the start states come from a JAX key derived from ``seed`` (split once per phase, as the JAX path
does); ``state_dict`` / ``load_state_dict`` save and restore it with the phase counter, so a resumed run draws
the same start states. The policy and std-critic are used in place (one process): ``update_policy_weights_`` is
a no-op kept for TorchRL's collector interface.
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from cacto_algo import buffer as replay
from cacto_algo import evaluate, run
from cacto_algo.config import CactoConfig
from cacto_algo.phase import Phase, to_phase
from cacto_envs.adapters.torch import TorchTask
from cacto_envs.task import Params, Task


@functools.partial(jax.jit, static_argnames=("task", "n"))
def _targets(task: Task, params: Params, xs, us, value_grad, n: int) -> dict:
    """The TD(n) rows of every solution of a batch (B (T + 1) rows) with their observations and Jacobians."""
    rows = jax.vmap(replay.td_targets, in_axes=(None, None, 0, 0, 0, None))(task, params, xs, us, value_grad, n)
    flat = jax.tree_util.tree_map(lambda a: a.reshape((-1, *a.shape[2:])), rows)
    obs = jax.vmap(task.observation, in_axes=(0, None))
    return {
        "state": flat.x,
        "observation": obs(flat.x, params),
        "observation_jacobian": jax.vmap(jax.jacfwd(task.observation), in_axes=(0, None))(flat.x, params),
        "cost_to_go": flat.cost_to_go[:, None],
        "bootstrap_state": flat.x_boot,
        "bootstrap_observation": obs(flat.x_boot, params),
        "done": flat.done[:, None],
        "value_gradient": flat.value_grad,
        "terminal": flat.terminal[:, None],
    }


class TrajOptCollector:
    """CACTO's TO phase as an iterable (see the module docstring).

    Args:
      task: a registered id, a Task or a :class:`~cacto_envs.adapters.torch.TorchTask`.
      policy: observation -> action in [-1, 1]^m (a TensorDictModule, e.g. ``modules.actor_module(...)``); its
        in_key is read from it. Used from the second phase on.
      config: the CactoConfig (to_problems, reduced_fraction, start_sampling, oversampling, to_budget,
        to_compaction, td_n).
      std_critic: observation -> log-variance (a TensorDictModule); required when ``config.start_sampling`` is
        "biased".
      seed: the seed of the start states.
      total_phases: stop after this many phases (None: iterate until the caller stops).
      device: where the yielded TensorDicts live.
      params: task params (default ``task.default_params()``).
    """

    def __init__(
        self,
        task: TorchTask | Task | str,
        policy: TensorDictModule,
        config: CactoConfig,
        *,
        std_critic: TensorDictModule | None = None,
        seed: int = 0,
        total_phases: int | None = None,
        device: torch.device | str = "cpu",
        params: Params | None = None,
    ):
        self.torch_task = task if isinstance(task, TorchTask) else TorchTask(task, params)
        self.task = self.torch_task.task
        self.params = self.torch_task.params if params is None else params
        if config.start_sampling == "biased" and std_critic is None:
            raise ValueError("start_sampling='biased' needs a std_critic module")
        if total_phases is not None and total_phases < 1:
            raise ValueError(f"total_phases must be >= 1 or None, got {total_phases}")
        seed = run.check_seed(seed)
        self.policy, self.std_critic, self.config = policy, std_critic, config
        self.total_phases, self.device = total_phases, torch.device(device)
        self.phase = 0
        self.key = jax.random.PRNGKey(seed)
        self.last_phase: dict = {}
        self.last_result: Phase | None = None

    # ---- TorchRL's collector interface --------------------------------------------------------------------
    def __iter__(self):
        while self.total_phases is None or self.phase < self.total_phases:
            yield self.next()

    def __len__(self) -> int:
        if self.total_phases is None:
            raise TypeError("an unbounded TrajOptCollector has no length")
        return self.total_phases

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        """Reseed the start states; returns the seed (TorchRL's signature)."""
        self.key = jax.random.PRNGKey(seed)
        return seed

    def update_policy_weights_(self, *args, **kwargs) -> None:
        """No-op: the collector uses the policy module in place."""

    def shutdown(self) -> None:
        """Nothing to release (no worker processes)."""

    def state_dict(self) -> dict:
        return {"phase": self.phase, "key": np.asarray(jax.random.key_data(self.key) if _typed(self.key) else self.key)}

    def load_state_dict(self, state: dict) -> None:
        self.phase = int(state["phase"])
        self.key = jnp.asarray(np.asarray(state["key"]), jnp.uint32)

    # ---- one TO phase -----------------------------------------------------------------------------------------
    def policy_actions(self, obs: np.ndarray) -> np.ndarray:
        """The policy on a batch of observations [B, obs_dim] (numpy float32): its actions [B, m] (numpy)."""
        td = TensorDict({self.policy.in_keys[0]: torch.tensor(obs)}, batch_size=obs.shape[:1])
        with torch.no_grad():
            return self.policy(td).get(self.policy.out_keys[0]).numpy()

    def policy_controls(self, x0s) -> torch.Tensor:
        """The policy's closed-loop rollout from ``x0s`` [B, n]: the physical controls [B, T, m] (float32 torch).

        ``cacto_algo.evaluate.policy_rollout`` with the policy as a host callable (:meth:`policy_actions`): the
        task's own hooks step the states, the policy is called once per step on the batch.
        """
        return torch.as_tensor(self._actor_controls(x0s))

    def _actor_controls(self, x0s) -> np.ndarray:
        x0s = np.asarray(x0s, np.float32)
        return evaluate.policy_rollout(self.task, self.policy_actions, x0s, self.params, host=True)

    def _log_variance(self, xs: jax.Array) -> np.ndarray:
        obs = self.torch_task.observation(torch.from_numpy(np.array(xs, np.float32)))
        with torch.no_grad():
            td = TensorDict({self.std_critic.in_keys[0]: obs}, batch_size=obs.shape[:1])
            return self.std_critic(td).get(self.std_critic.out_keys[0]).reshape(-1).numpy()

    def next(self) -> TensorDict:
        """Run one TO phase and return its samples (see the module docstring)."""
        t0 = time.perf_counter()
        i, config, task, params = self.phase, self.config, self.task, self.params
        log_variance = None if self.std_critic is None else self._log_variance
        result = to_phase(task, params, config, i, self.key, self._actor_controls, log_variance)
        self.key, sol, keep = result.key, result.solution, result.keep
        rows = jax.device_get(_targets(task, params, sol.xs, sol.us, sol.value_grad, n=config.td_n))
        mask = np.repeat(keep, task.horizon + 1)
        data = TensorDict(
            {
                k: torch.as_tensor(np.ascontiguousarray(v[mask]), device=self.device).to(
                    torch.bool if v.dtype == bool else torch.float32
                )
                for k, v in rows.items()
            },
            batch_size=[int(mask.sum())],
            device=self.device,
        )
        self.last_result = result
        self.last_phase = {
            "phase": i,
            "to_kept": int(keep.sum()),
            **result.metrics(),
            "to_seconds": time.perf_counter() - t0,
        }
        self.phase += 1
        return data


def _typed(key) -> bool:
    return jnp.issubdtype(key.dtype, jax.dtypes.prng_key)


__all__ = ["TrajOptCollector"]
