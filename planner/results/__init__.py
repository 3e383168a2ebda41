"""Result records and result folders: :class:`~planner.results.result.PlanResult`, the out-folder
rules (``outfolder``), the CSV and JSON readers (``csvio``) and the robot formats (``export``).
"""
