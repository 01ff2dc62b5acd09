"""The paper's figures and claims (``reproduce``) and the analysis behind them (``analysis``).

Needs the ``paper`` extra: ``pip install 'jam_env[paper]'``.
"""
