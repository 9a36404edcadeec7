"""Verification of a controller against its spec: checks, certificates, verdicts.

The package is also ``fimp verify``'s function: the package root makes ``fuzzimp.verify(spec,
design=None, *, out=None, sign=None, progress=None)`` call the application layer's verify (its
signature and documentation are that function's). Inside the library,
:func:`fuzzimp.verify.run.verify` computes the checks of a spec and a design record.
"""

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
