"""What the studies share: one study contract, and progress, caches, cells and output files.

Submodules, by concern:

============  =====================================================================================
``config``    :func:`setting` and :class:`StudyConfig`: a study's settings with their help, quick
              values and checkers; ``effective()``, ``validate()``, ``record()``
``checks``    the checkers of settings (``positive_int``, ``sequence_of(...)``, ...): those of
              :mod:`forcefit.validation`, called ``check(value, name)``
``cli``       options made from settings dataclasses and back; :class:`Mode`, :class:`Commands`
``study``     :class:`Result`, :class:`StudyDefinition` (the generated ``main`` and
              ``reproduce``), :func:`start` and :func:`finish`
``progress``  :class:`Reporter`, :class:`Progress`, :func:`log`
``cells``     :class:`Cache`, :func:`read_cell`, :func:`run_cells`
``output``    JSON-ready values, atomic files, ``summary.json`` and ``run.json``, report tables
============  =====================================================================================

Progress goes through one *reporter*: by default every message is a line on stderr (or the
stream a :class:`Progress` names); ``python -m studies reproduce`` installs progress bars with
:func:`reporting`, and the same messages then scroll above the bars.

The study contract
------------------
Every study module has:

1. ``Config``: a frozen dataclass subclassing :class:`StudyConfig`, with
   ``study: ClassVar[str] = "<name>"`` and every field a ``setting(default, help=...)`` that
   carries its quick value (``quick=``: a value, or a callable such as ``at_most(25)``), its
   checker (``check=``, from :mod:`studies._common.checks`) and, where the defaults do not fit,
   its option's name, metavar, choices and nargs. ``out``, ``quick``, ``n_jobs`` and ``verbose``
   are inherited (redeclare ``quick`` only to say what quick mode does beyond the quick values,
   with ``quick=True`` when ``run`` reads ``config.quick``); rules between settings go in
   ``check()``; no ``effective()`` or ``validate()`` of its own, and no default written twice.
2. ``run(config=None) -> Result``: it begins with ``config, out, clock = start(Config, config)``,
   writes its tables and figures into ``out``, and ends with ``return finish(result, summary,
   report)``, which writes ``summary.json`` (``"config": config.record()``) and ``run.json``
   (:func:`write_summary`) and ``report.md``; the :class:`Result` (a subclass only to add
   attributes of its own) holds the run's wall time, ``clock()``.
3. ``headline_rows(summary)``: the rows ``(quantity, the thesis's number, ours)`` of the combined
   report, beside the study (``studies.reproduce`` reads them from there).
4. ``STUDY = StudyDefinition(Config, run, headline_rows, description="...")``,
   ``main = STUDY.main``, ``reproduce = STUDY.reproduce`` and
   ``if __name__ == "__main__": sys.exit(main())``: no ``build_parser``, no argparse, no
   ``reproduce`` or ``*Result`` class of its own. The registry entry
   (``studies.reproduce.STUDIES``) stays ``"studies.<name>:reproduce"``.
5. Its options from before the conversion (``python -m studies.<name> --help``), and the ones it
   adds, are listed in ``tests/studies/test_cli.py``, and that test passes: the same names,
   metavars, nargs, choices and defaults, refused values with the same messages.
6. A study that fits data takes ``data = data_setting(...)`` (a long CSV read with
   :func:`forcefit.data.read_csv`) and ``fps = fps_setting()`` for a CSV without an fps column.
7. Measured results are on its page, ``docs/studies/<name>.md``, not in its docstrings.
"""

from studies._common.cells import Cache, episodes_cell, read_cell, run_cells
from studies._common.checks import (
    Check,
    integer_at_least,
    is_integer,
    is_number,
    items_of,
    non_negative_int,
    non_negative_ints,
    non_negative_number,
    non_negative_numbers,
    nonzero_int,
    one_of,
    optional,
    positive_int,
    positive_ints,
    positive_number,
    positive_numbers,
    sequence_of,
)
from studies._common.cli import Commands, Mode, add_arguments, from_arguments
from studies._common.config import (
    NOT_QUICK,
    Setting,
    StudyConfig,
    at_most,
    check_settings,
    data_setting,
    first,
    fps_setting,
    read_data_csv,
    setting,
    settings,
)
from studies._common.output import (
    RUN_KEYS,
    compare_results,
    digest,
    file_digest,
    fmt,
    json_ready,
    markdown_table,
    records,
    split_run_facts,
    summary_differences,
    write_json_atomically,
    write_summary,
)
from studies._common.progress import Progress, Reporter, log, reporter, reporting
from studies._common.study import (
    Clock,
    HeadlineRow,
    Result,
    StudyDefinition,
    build_parser,
    finish,
    run_command_line,
    start,
)

__all__ = [
    "NOT_QUICK",
    "RUN_KEYS",
    "Cache",
    "Check",
    "Clock",
    "Commands",
    "HeadlineRow",
    "Mode",
    "Progress",
    "Reporter",
    "Result",
    "Setting",
    "StudyConfig",
    "StudyDefinition",
    "add_arguments",
    "at_most",
    "build_parser",
    "check_settings",
    "data_setting",
    "compare_results",
    "digest",
    "file_digest",
    "finish",
    "first",
    "fmt",
    "fps_setting",
    "from_arguments",
    "integer_at_least",
    "is_integer",
    "is_number",
    "items_of",
    "json_ready",
    "log",
    "markdown_table",
    "non_negative_int",
    "non_negative_ints",
    "non_negative_number",
    "non_negative_numbers",
    "nonzero_int",
    "one_of",
    "optional",
    "positive_int",
    "positive_ints",
    "positive_number",
    "positive_numbers",
    "episodes_cell",
    "read_cell",
    "read_data_csv",
    "records",
    "reporter",
    "reporting",
    "run_cells",
    "run_command_line",
    "sequence_of",
    "setting",
    "settings",
    "split_run_facts",
    "summary_differences",
    "start",
    "write_json_atomically",
    "write_summary",
]
