"""Plant parameters and contact stiffness estimated from measured logs (``fimp identify``).

:func:`read_log` checks a log; :func:`identify_motor` fits the motor to a free-space log on the
toolkit's own plant graph; :func:`identify_contact` estimates K_e (and D_e) from a contact log and
suggests a ``stiffness_range``. docs/identify.md states the method and what it proves.
"""

from fuzzimp.design.identify.contact import ContactFit, identify_contact
from fuzzimp.design.identify.log import Log, read_log
from fuzzimp.design.identify.motor import Direction, Estimate, MotorFit, identify_motor

__all__ = ["Log", "read_log", "MotorFit", "Estimate", "Direction", "identify_motor", "ContactFit", "identify_contact"]
