"""reachcast: recordings to versioned datasets, models and reports.

Importing the package first pins every CPU-dispatching library to one instruction-set level
(`stages.cpu`), before any of them loads, so a run gives the same bytes on every x86-64 CPU.
"""

from stages import cpu as _cpu
from stages.core import environment as _environment  # these two: the stdlib only
from stages.core import interrupts as _interrupts

_cpu.apply()
_interrupts.early()  # a signal while the libraries import: one line, not a traceback
if _interrupts.is_command():
    _environment.check()  # a Python without the project's libraries: one line naming the fix
