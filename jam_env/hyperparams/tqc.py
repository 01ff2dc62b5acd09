"""RL-Zoo's ``--conf-file jam_env.hyperparams.tqc``: the TQC hyperparameters of every registered task."""

from . import zoo_hyperparams

hyperparams = zoo_hyperparams("tqc")
