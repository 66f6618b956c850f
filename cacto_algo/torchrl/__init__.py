"""CACTO-BIC as TorchRL components (needs the ``torch`` extra: ``pip install "cacto[torch]"``).

    from cacto_algo.torchrl import CactoActor, CactoCritic, CactoLoss, StdCriticLoss, TrajOptCollector, train

* :mod:`~cacto_algo.torchrl.modules`: the SIREN / ReLU / ELU critic and the tanh-bounded actor (torch modules with
  the JAX path's widths and initializations; weights move between the two paths);
* :mod:`~cacto_algo.torchrl.losses`: :class:`CactoLoss` (critic: value or Sobolev on TD(n) targets with a target
  critic that ``torchrl.objectives.SoftUpdate`` updates; actor: through the task's own dynamics and cost) and
  :class:`StdCriticLoss` (the std-critic's Gaussian NLL), TorchRL ``LossModule``s;
* :mod:`~cacto_algo.torchrl.collector`: :class:`TrajOptCollector`, the TO phase as an iterable of TensorDicts
  of targets for a TorchRL ``ReplayBuffer``;
* :mod:`~cacto_algo.torchrl.trainer`: :func:`train`, the loop composed from them (the runner's
  ``cacto-bic-torchrl``).
"""

from cacto_algo.torchrl.collector import TrajOptCollector
from cacto_algo.torchrl.losses import CactoLoss, StdCriticLoss
from cacto_algo.torchrl.modules import CactoActor, CactoCritic, actor_module, critic_module
from cacto_algo.torchrl.trainer import train

__all__ = [
    "CactoActor",
    "CactoCritic",
    "actor_module",
    "critic_module",
    "CactoLoss",
    "StdCriticLoss",
    "TrajOptCollector",
    "train",
]
