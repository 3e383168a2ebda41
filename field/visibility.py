"""The registry of visibility models (one place): serialized name -> class, and
:func:`visibility_from_dict`.

The models live in modules of their own: :mod:`field.visibility_models` (the paper's
:class:`QuadraticVisibility`, the exact :class:`ConeVisibility` and :class:`PinholeCamera`) and
:mod:`field.harmonic` (:class:`HarmonicVisibility`). Their names are re-exported here, so
``from field.visibility import QuadraticVisibility`` keeps working. :func:`check_nonnegative`
verifies a separable model's certificate of ``v >= 0`` (:mod:`field.nonnegative`).
"""

from __future__ import annotations

from .harmonic import HarmonicVisibility
from .nonnegative import LukacsCertificate, check_certificate
from .visibility_models import (
    BASIS_HARMONIC,
    BASIS_QUADRATIC,
    ConeVisibility,
    PinholeCamera,
    QuadraticVisibility,
    check_half_fov,
)

__all__ = [
    "QuadraticVisibility",
    "ConeVisibility",
    "PinholeCamera",
    "HarmonicVisibility",
    "BASIS_QUADRATIC",
    "BASIS_HARMONIC",
    "VISIBILITY_TYPES",
    "check_half_fov",
    "check_nonnegative",
    "visibility_from_dict",
    "LukacsCertificate",
]

#: Registry of visibility model types by their serialized name (``to_dict()["type"]``).
VISIBILITY_TYPES = {
    "quadratic": QuadraticVisibility,
    "cone": ConeVisibility,
    "pinhole": PinholeCamera,
    "harmonic": HarmonicVisibility,
}


def visibility_from_dict(data):
    """Rebuild a visibility model from its ``to_dict()`` form (registry of model types)."""
    kind = data.get("type")
    cls = VISIBILITY_TYPES.get(kind)
    if cls is None:
        raise ValueError(f"visibility.type: unknown model {kind!r}; known: {sorted(VISIBILITY_TYPES)}")
    kwargs = {k: v for k, v in data.items() if k != "type"}
    if hasattr(cls, "from_dict"):
        return cls.from_dict(kwargs)
    return cls(**kwargs)


def check_nonnegative(model):
    """Check that a separable visibility model (quadratic or harmonic) is certified ``v >= 0`` on
    ``[-1, 1]``: it carries a :class:`~field.nonnegative.LukacsCertificate` whose Gram factors
    reconstruct its Legendre coefficients (to ``field.tolerances.SOS_CERTIFICATE_RTOL``).

    Returns
    -------
    float: the largest coefficient deviation. Raises ValueError (no certificate, or a mismatch).
    """
    if not isinstance(model, (QuadraticVisibility, HarmonicVisibility)):
        raise ValueError(f"visibility: expected a QuadraticVisibility or HarmonicVisibility, got {type(model).__name__}")
    if model.certificate is None:
        raise ValueError(f"visibility: the {model.to_dict()['type']} model carries no certificate of v >= 0 (fit it "
                         "with nonnegative=True)")  # fmt: skip
    return check_certificate(model.legendre, model.certificate)
