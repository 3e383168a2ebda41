"""Evaluation of saved plans and trajectories: the simulated localizer (``localization``) and the
result-folder evaluation that writes ``localization.json`` (``evaluate``).
"""
