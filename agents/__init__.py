"""Controllers for ``JamDrag-v0``: baselines, PPO training, evaluation and the main job."""
