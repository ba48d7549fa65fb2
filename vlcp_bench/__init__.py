"""vlcp-bench: the paper's experiments (sweeps, resume, analysis, plots, report).

Depends on ``vlcp_gym``, ``agents`` and ``tasks``; nothing depends on it.
"""
