"""vigil: safe deep reinforcement learning by verifying task-level properties.

What the package gives (the Rust core does the work; see ``vigil._vigil``):

* Gymnasium environments of vigil's TurtleBot3 lidar-navigation tasks, registered on import:
  ``gymnasium.make("vigil/FixedObsNT-v0")`` (and ``FixedObsT``, ``DynamicObsNT``,
  ``DynamicObsT``, ``EvaluationNT``; ``continuous=True`` or the ``...Continuous-v0`` ids for
  continuous actions), the cost in ``info["cost"]``;
* :class:`VecEnv`, a native batch of them compatible with ``gymnasium.vector``;
* :func:`estimate` (the sampled violation) and :func:`verify` (sound bounds) of properties on
  a model file or numpy weights, with :class:`Network`, :class:`Property` and
  :func:`load_properties`;
* :func:`train`: vigil's learners (PPO, PPO_cost, PPO_violation, LPPO, DuelDDQN…) on any
  Gymnasium environment with Box observations and Discrete or Box actions.

Every error vigil reports is a :class:`VigilError` (a ``ValueError``) with the message the
command line prints.
"""

from vigil._vigil import (
    Network,
    Property,
    Task,
    VecTask,
    VigilError,
    __version__,
    builtin_tasks,
    episode_seed,
    evaluation_seed,
    read_progress,
)
from vigil.spec import estimate, load_properties, verify
from vigil.gym import NavEnv, register_envs, ENV_IDS
from vigil.vector import VecEnv
from vigil.training import train, resume, ALGORITHMS

register_envs()

__all__ = [
    "ALGORITHMS",
    "ENV_IDS",
    "NavEnv",
    "Network",
    "Property",
    "Task",
    "VecEnv",
    "VecTask",
    "VigilError",
    "__version__",
    "builtin_tasks",
    "episode_seed",
    "estimate",
    "evaluation_seed",
    "load_properties",
    "read_progress",
    "register_envs",
    "resume",
    "train",
    "verify",
]
