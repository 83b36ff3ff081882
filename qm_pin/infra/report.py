"""Terminal output of the commands: short human tables, the JSON form, progress bars.

One home for what ``qm-pin simulate``, ``optimize`` and ``validate`` print:

* :func:`table` aligns rows under a header (numbers as ``%.3g``, ``None`` as ``n/a``);
* :func:`simulation_table`, :func:`optimization_table` are the short summaries of a run
  (tracking errors or cost, status, where the files are); the whole record stays in the
  ``summary.json`` each command writes;
* :func:`emit_json` writes a report as JSON to a file, or to stdout for ``--json -``;
* :func:`progress_bar` is a tqdm bar over simulated time: a widget in Jupyter (text there
  without ipywidgets), text in a terminal, nothing when stderr is not a terminal otherwise
  (logs, pipes), so no carriage returns end up in files.

Nothing here computes a figure: every number comes from the summary it is given.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from .atomic import write_text
from .errors import QmPinError

#: Channels of the simulation's tracking table, with their units.
CHANNELS = (("x", "m"), ("y", "m"), ("z", "m"), ("psi", "rad"), ("th1", "rad"),
            ("th2", "rad"))


def fmt(value: Any) -> str:
    """A cell: floats to 3 significant digits, None (not computed) as 'n/a'."""
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f"{value:.3g}" if 1e-3 <= abs(value) < 1e5 or value == 0 else f"{value:.2e}"
    return str(value)


def table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """Rows under ``header``: first column left-aligned, the others right-aligned."""
    cells = [list(map(str, header))] + [[fmt(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = []
    for r in cells:
        parts = [r[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(r[1:], widths[1:])]
        lines.append("  ".join(parts).rstrip())
    return "\n".join(lines)


def files_lines(paths: Mapping[str, Any]) -> list[str]:
    """'files:' then one indented line per written file."""
    if not paths:
        return []
    width = max(len(k) for k in paths)
    return ["files:"] + [f"  {k:<{width}}  {p}" for k, p in paths.items()]


def simulation_table(summary: Mapping[str, Any], paths: Mapping[str, Any]) -> str:
    """Status, tracking errors per channel (rms, max for t >= tracking_from_s), files."""
    tracking = summary.get("tracking", {})
    rows = [(ch, unit, tracking.get(ch, {}).get("rms"), tracking.get(ch, {}).get("max"))
            for ch, unit in CHANNELS if ch in tracking]
    since = summary.get("tracking_from_s")
    reason = summary.get("status_reason")
    head = [f"status: {summary['status']}" + (f" ({reason})" if reason else ""),
            f"simulated {fmt(summary.get('sim_time_s'))} s in "
            f"{fmt(summary.get('wall_time_s'))} s wall "
            f"({fmt(summary.get('real_time_factor'))}x real time); max rotor speed "
            f"{fmt(summary.get('max_rotor_speed'))} rad/s, saturated "
            f"{fmt(summary.get('saturated_time_s'))} s",
            "",
            f"tracking error (t >= {fmt(since)} s)" if since is not None else "tracking error"]
    body = table(("channel", "unit", "rms", "max"), rows)
    return "\n".join(head + [body, ""] + files_lines(paths))


def optimization_table(summary: Mapping[str, Any], paths: Mapping[str, Any],
                       notes: Sequence[str] = ()) -> str:
    """Solver, status, iterations, time, cost, end-effector error, constraints, files."""
    keys = (("problem", "problem", ""), ("vehicle", "vehicle", ""), ("solver", "solver", ""),
            ("status", "status", ""), ("iterations", "iterations", ""),
            ("solve time", "solve_time_s", "s"), ("cost", "cost", ""),
            ("end-effector error", "ee_final_error_m", "m"),
            ("max constraint violation", "max_constraint_violation", ""))
    rows = [(label, fmt(summary[key]) + (f" {unit}" if unit else ""))
            for label, key, unit in keys if key in summary]
    if "active_bounds" in summary:
        rows.append(("active bounds", ", ".join(summary["active_bounds"]) or "none"))
    if isinstance(summary.get("cost"), float):  # the cost to all its digits, for comparisons
        rows = [(k, f"{summary['cost']:.6g}" if k == "cost" else v) for k, v in rows]
    width = max(len(k) for k, _ in rows)
    lines = [f"{k:<{width}}  {v}" for k, v in rows]
    return "\n".join(lines + list(notes) + [""] + files_lines(paths)).rstrip()


def to_json(report: Any) -> str:
    """The report as indented JSON (non-finite numbers as JSON's NaN/Infinity, as json does)."""
    return json.dumps(report, indent=2) + "\n"


def emit_json(report: Any, target: str, stream=None) -> Path | None:
    """Write ``report`` as JSON to ``target``: '-' is stdout (returns None), else a file.

    The file is written atomically (:func:`qm_pin.infra.atomic.write_text`): an interrupted run
    never leaves half a JSON file, and nothing is written once a signal has arrived.
    """
    text = to_json(report)
    if target == "-":
        (stream or sys.stdout).write(text)
        return None
    path = Path(target)
    try:
        write_text(path, text)
    except OSError as exc:
        raise QmPinError(f"cannot write {target}: {exc.strerror}") from None
    return path


def _in_notebook() -> bool:
    """True inside a Jupyter kernel (ipykernel loaded and an IPython kernel running)."""
    shell = sys.modules.get("IPython")
    if shell is None or "ipykernel" not in sys.modules:
        return False
    try:
        return shell.get_ipython() is not None and hasattr(shell.get_ipython(), "kernel")
    except Exception:  # noqa: BLE001 - any IPython oddity: not a notebook
        return False


def _bar_class(disable: bool | None):
    """tqdm's class and ``disable`` for this process: the widget in Jupyter when ipywidgets
    is there, else text (Jupyter renders the carriage returns; a terminal too; anything else
    that is not a terminal gets nothing, tqdm's ``disable=None``)."""
    if _in_notebook():
        try:
            import ipywidgets  # noqa: F401
            from tqdm.notebook import tqdm
        except ImportError:
            from tqdm import tqdm
        return tqdm, (False if disable is None else disable)
    from tqdm import tqdm
    return tqdm, disable


class ProgressBar:
    """Progress over simulated time ``total`` (s): call it with the time done, then close().

    A tqdm bar: a widget in Jupyter (with ipywidgets), text in a terminal, nothing when the
    stream is not a terminal outside Jupyter (``disable=None``), so logs get no carriage
    returns.
    """

    def __init__(self, total: float, desc: str = "simulating", stream=None,
                 disable: bool | None = None) -> None:
        tqdm, disable = _bar_class(disable)
        self.total = float(total)
        self._bar = tqdm(total=self.total, desc=desc, unit="s", unit_scale=False,
                         file=stream if stream is not None else sys.stderr, disable=disable,
                         leave=True, dynamic_ncols=True,
                         bar_format="{desc}: {percentage:3.0f}%|{bar}| t = {n:.2f}/"
                                    "{total:.2f} s [{elapsed}<{remaining}]")

    def __call__(self, t_done: float) -> None:
        t = min(max(float(t_done), 0.0), self.total)
        if t > self._bar.n:
            self._bar.update(t - self._bar.n)

    def close(self) -> None:
        """End the bar (idempotent)."""
        self._bar.close()


def progress_bar(total: float, desc: str = "simulating", stream=None,
                 disable: bool | None = None) -> ProgressBar:
    """A :class:`ProgressBar` over ``total`` seconds of simulated time."""
    return ProgressBar(total, desc, stream, disable)
