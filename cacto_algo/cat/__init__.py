"""CaT, Constraints as Terminations (Chane-Sane et al. 2024, arXiv:2403.18765): the AlienGO tracker's learner.

- :mod:`cacto_algo.cat.core`: the spec (:class:`~cacto_algo.cat.core.CaTSpec`) and the maths as pure JAX
  functions (``init``, ``update``, ``termination_probabilities``, ``shaped_reward``, ``cat_gae``); the
  definitions live there.
- :mod:`cacto_algo.cat.brax_ppo`: a Brax env wrapper (``CaTBraxWrapper``) and a PPO loop on Brax's building
  blocks whose GAE discounts with gamma (1 - delta_t) (``train``, ``Learner``).
- :mod:`cacto_algo.cat.host_ppo`: the same learner on a host-side Gymnasium vector env (MuJoCo's C physics).
- :mod:`cacto_algo.cat.torchrl`: the torch twin of ``update`` and TorchRL components (``CaTTransform``,
  ``CaTGAE``); it needs the ``torch`` extra (``pip install "cacto[torch]"``).

Import the submodule you need (``from cacto_algo.cat import core``): importing this package imports neither torch
nor Brax.
"""
