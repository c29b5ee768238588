"""Design studies: sweep a base problem over axes, design every point, tabulate.

A study file (TOML, see :mod:`schedopt.study.spec`) names a base problem and the
axes to sweep; :func:`run_study` designs (and optionally simulates) every point of
their Cartesian product, on local processes or a Dask cluster, appending each
finished point to a journal so an interrupted study resumes where it stopped, and
writes one tidy table with JSON metadata and summary figures
(:mod:`schedopt.study.runner`).

Every point has a stable id (a hash of its problem changes) and a seed derived from
the study seed and that id, so the results depend neither on the backend nor on the
order in which points finish.
"""

from .backends import DaskBackend, ProcessBackend, SerialBackend, make_backend
from .point import run_task
from .runner import Journal, StudyResult, columns, run_study, table_text
from .spec import GRADE_AXIS, Axis, Mark, Study, StudyPoint, load_study, parse_study

__all__ = ["Axis", "DaskBackend", "GRADE_AXIS", "Journal", "Mark", "ProcessBackend", "SerialBackend",
           "Study", "StudyPoint", "StudyResult", "columns", "load_study", "make_backend", "parse_study",
           "run_study", "run_task", "table_text"]
