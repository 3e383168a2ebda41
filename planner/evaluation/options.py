"""The scenario section of the localization evaluation (``localization:``), beside the
options it fills (:class:`planner.evaluation.localization.LocalizationOptions`); its ``init``
choices are the simulation's registry :data:`planner.evaluation.localization.INIT_MODES`."""

from __future__ import annotations

from dataclasses import dataclass

from scenes.schema import spec_field as _f
from scenes.tolerances import MAX_LANDMARKS

from .localization import INIT_MODES

__all__ = ["LocalizationSpec"]


@dataclass(frozen=True)
class LocalizationSpec:
    """The localization evaluation along the planned path (``localization:``); fills
    :class:`planner.evaluation.localization.LocalizationOptions`
    (:func:`planner.evaluation.evaluate.localization_options`)."""

    min_landmarks: int = _f(6, kind="int", ge=3, le=MAX_LANDMARKS,
                            doc="Fewer visible landmarks than this = localization failure.")
    init: str = _f("previous", kind="str", choices=INIT_MODES,
                   doc="Pose initial guess: the `previous` estimate or the truth plus noise.")
    init_noise_position: float = _f(0.05, kind="float", ge=0.0, unit="m", doc="Position noise of truth_noise (std).")
    init_noise_rotation_deg: float = _f(2.0, kind="float", ge=0.0, le=180.0, unit="deg",
                                        doc="Rotation noise of truth_noise (std).")
