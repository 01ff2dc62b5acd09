"""RL-Zoo's ``--conf-file jam_env.hyperparams.a2c``: the A2C hyperparameters of every registered task."""

from . import zoo_hyperparams

hyperparams = zoo_hyperparams("a2c")
