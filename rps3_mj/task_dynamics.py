"""Old (0.1) spelling, kept for code written against that README: the names
:data:`rps3_mj.public.OLD_SPELLINGS` lists for ``rps3_mj.task_dynamics``, nothing else. New code
imports them from their home (see :mod:`rps3_mj.public`)."""

from rps3_mj.public import export

__all__ = export(__name__, globals())
del export
