"""RL-Zoo's ``--conf-file jam_env.hyperparams.td3``: the TD3 hyperparameters of every registered task."""

from . import zoo_hyperparams

hyperparams = zoo_hyperparams("td3")
