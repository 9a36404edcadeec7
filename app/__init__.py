"""The application layer: every ``fimp`` command as one library function.

``cli.py`` parses arguments, calls one of these, prints what it returns and maps it to an exit
code; ``fuzzimp.<name>`` is the same function, so a notebook and the command line run one
program. Each takes a spec as a :class:`~fuzzimp.design.spec.Spec`, a TOML path or ``None``,
a design as a ``Design``, a design.json record or path (:mod:`fuzzimp.app.inputs`), writes its
run folder only when given ``out`` (one transaction, claimed before any work), never prints
(``progress=`` receives one line per stage), and returns a result object.

=========================  ==================================  =====================================
command                    function                            returns
=========================  ==================================  =====================================
``fimp model``             :func:`model`                       dict of transfer functions
``fimp simulate``          :func:`simulate`                    :class:`Simulation`
``fimp design``            :func:`design` (``fuzzimp.optimise``) :class:`~fuzzimp.Design`
``fimp design --pareto``   :func:`pareto`                      :class:`ParetoStudy`
``fimp verify``            :func:`verify`                      :class:`~fuzzimp.VerificationRun`
``fimp verify --reproduce``  :func:`reproduce`                 ``Reproduction``
``fimp signoff``           :func:`signoff`                     :class:`SignoffResult`
``fimp report``            :func:`report`                      :class:`ReportResult`
``fimp certificate check``  :func:`check_certificate`          :class:`CertificateCheck`
``fimp identify``          :func:`identify`                    :class:`Identification`
``fimp commission``        :func:`commission`                  :class:`CommissionResult`
``fimp export``            :func:`export`                      ``GeneratedController``
``fimp fis export|eval|show``  :func:`fis_export`, :func:`fis_eval`, :func:`fis_show`
``fimp keygen``            :func:`fuzzimp.generate_key`        ``SigningKey``
=========================  ==================================  =====================================

Persistence lives in :mod:`fuzzimp.reports` (the writers and readers of run folders), rendering
in :mod:`fuzzimp.reports` too (the report's document, HTML and PDF), computation in
:mod:`fuzzimp.design` and :mod:`fuzzimp.verify`; this package only orders them.
"""

from importlib import import_module

_HOMES = {  # imported on first use: the reviewer's commands (records) load no solver
    "model": "axis", "simulate": "axis", "Simulation": "axis", "identify": "axis", "Identification": "axis",
    "export": "axis", "fis_export": "axis", "fis_eval": "axis", "FisEvaluation": "axis", "fis_show": "axis",
    "FisView": "axis", "design": "optimising", "optimise": "optimising", "pareto": "optimising", "ParetoStudy": "optimising",
    "verify": "verifying", "reproduce": "verifying", "signoff": "signing_off", "SignoffResult": "signing_off",
    "OPTIMISE": "signing_off", "report": "records", "ReportResult": "records", "check_certificate": "records",
    "CertificateCheck": "records", "commission": "commissioning", "CommissionResult": "commissioning",
}
__all__ = list(_HOMES)


def __getattr__(name: str):
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'fuzzimp.app' has no attribute {name!r}")
    value = getattr(import_module(f"fuzzimp.app.{home}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOMES))
