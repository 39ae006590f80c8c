"""One driver for the studies (``verify``, ``stomach2d``, ``stomach3d``, ``lung``) and the sweep's
progress: rank 6, above the physics, importing only :mod:`jaxmorph.io` (nothing physical).

A study is a list of :class:`Task` (a name and its JSON-able inputs). :class:`Study` runs them
one after the other with a study-given function, and owns what every study did by hand before:

* resume: a task whose ``<out>/<name>/result.json`` holds the required keys, the same inputs
  (compared by :func:`inputs_hash`) and a successful outcome is loaded instead of run;
* after each task, the summary files (JSON, CSV) rewritten atomically;
* progress lines through one ``say`` callable (``print`` by default, ``None`` quiet) and, on a
  terminal, a rich progress bar (:class:`ProgressBar`, also the sweep's);
* a typed :class:`TaskRecord` per task: its name, one ``ok`` flag (``converged`` of the stomach
  studies, ``status`` of the lung study, ``passed`` of verify) and the study's values;
* a fixed-width text table (:class:`Table` of :class:`Column`).
"""

from jaxmorph.study.progress import ProgressBar, sayer, step_reporter
from jaxmorph.study.runner import Study, Task, TaskRecord, inputs_hash
from jaxmorph.study.table import Column, Table, csv_text, yes_no

__all__ = ["Column", "ProgressBar", "Study", "Table", "Task", "TaskRecord", "csv_text", "inputs_hash", "sayer",
           "step_reporter", "yes_no"]
