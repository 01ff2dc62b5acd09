"""RL-Zoo's ``--conf-file jam_env.hyperparams.sac``: the SAC hyperparameters of every registered task."""

from . import zoo_hyperparams

hyperparams = zoo_hyperparams("sac")
