"""The paper's figures and claims (``reproduce``) and the analysis behind them (``analysis``).

Needs the ``paper`` extra: ``pip install '.[paper]'`` in a clone.
"""
