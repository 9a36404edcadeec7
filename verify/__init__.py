"""Verification of a controller against its spec: checks, certificates, verdicts.

The package is also its main function: ``fuzzimp.verify(spec)`` is :func:`verify`.
"""

import sys
import types

from fuzzimp.design.requirements import eq22_required_damping, stiffness_grid
from fuzzimp.design.model.linear import spectral_radii, stiffness_margin, transition_matrices
from fuzzimp.verify.lmi import LyapunovCertificate, common_lyapunov
from fuzzimp.verify.run import VerificationRun, verify
from fuzzimp.verify.verdict import Check, Verdict

__all__ = [
    "Check",
    "Verdict",
    "VerificationRun",
    "verify",
    "LyapunovCertificate",
    "common_lyapunov",
    "transition_matrices",
    "spectral_radii",
    "stiffness_margin",
    "stiffness_grid",
    "eq22_required_damping",
]


class _VerifyPackage(types.ModuleType):
    """``fuzzimp.verify(spec, ...)`` calls :func:`verify` (module ``__class__`` assignment, supported
    since Python 3.5), so the package reads as the function a notebook user expects."""

    def __call__(self, spec, **kwargs):
        return verify(spec, **kwargs)


sys.modules[__name__].__class__ = _VerifyPackage
