"""Presentation: matplotlib plots (``plots``) and the self-contained interactive 3D view
(``view``). Nothing below this layer imports it.
"""
