"""The study's data files: append-only CSV tables, written one whole row at a time.

``trials.csv`` gets one row per trial and ``responses.csv`` one per questionnaire, as
each ends. A row is written whole and forced to disk (``fsync``) before the next trial
starts, so a study cut at any moment (a crash, Ctrl-C, a power cut) loses at most the
trial in flight, never a row already written. :meth:`AppendOnlyTable.rows` reads what is
there; a last line without its newline is a row cut while it was written: it was never
a row, and :meth:`AppendOnlyTable.append` cuts it off (and says so) before it writes.
Nothing else ever rewrites the file.
"""

from __future__ import annotations

import csv
import io
import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

LOG = logging.getLogger(__name__)

TRIALS = "trials.csv"
RESPONSES = "responses.csv"

#: The columns of ``trials.csv``.
TRIAL_COLUMNS = (
    "participant",
    "condition",
    "position",
    "trial",
    "practice",
    "collided",
    "min_clearance_m",
    "completion_s",
    "force_rms_n",
    "completed",
    "input",
    "mcap",
)
#: NASA-TLX's six subscales, each 0–100 in steps of 5 (Hart & Staveland 1988).
SUBSCALES = ("mental", "physical", "temporal", "performance", "effort", "frustration")
#: The columns of ``responses.csv``.
RESPONSE_COLUMNS = (
    "participant",
    "condition",
    "position",
    *SUBSCALES,
    "raw_tlx",
    "weighted_tlx",
    "source",
)


class AppendOnlyTable:
    """A CSV file that rows are only ever appended to (see the module docstring).

    Parameters
    ----------
    path : pathlib.Path
        The file (made with its header on the first append).
    columns : sequence of str
        Its header.
    """

    def __init__(self, path: Path, columns: Sequence[str]) -> None:
        self.path = path
        self.columns = tuple(columns)

    def _text(self) -> str:
        if not self.path.exists():
            return ""
        return self.path.read_bytes().decode("utf-8")

    def rows(self) -> list[dict[str, str]]:
        """Return the complete rows, in order.

        Returns
        -------
        list of dict
            ``{column: text}`` per row.

        Raises
        ------
        ValueError
            If the file's header is not this table's columns.
        """
        text = self._text()
        if not text:
            return []
        complete = text if text.endswith("\n") else text[: text.rfind("\n") + 1]
        reader = csv.reader(io.StringIO(complete, newline=""))
        header = next(reader, None)
        if header is None:
            return []
        if tuple(header) != self.columns:
            raise ValueError(f"{self.path}: expected the columns {','.join(self.columns)}")
        return [dict(zip(self.columns, row, strict=True)) for row in reader]

    def append(self, row: Mapping[str, object]) -> None:
        """Append ``row`` (every column, nothing else) and force it to disk.

        Parameters
        ----------
        row : mapping
            ``{column: value}``; floats are written with ``repr`` (they read back exactly).

        Raises
        ------
        ValueError
            If ``row`` misses a column or has one the table does not.
        """
        if set(row) != set(self.columns):
            missing = sorted(set(self.columns) - set(row))
            extra = sorted(set(row) - set(self.columns))
            raise ValueError(
                f"row must have the columns of {self.path.name}: missing {missing}, unknown {extra}"
            )
        text = self._text()
        self.rows()  # the header is checked before anything is added
        buffer = io.StringIO(newline="")
        writer = csv.writer(buffer, lineterminator="\n")
        if not text:
            writer.writerow(self.columns)
        writer.writerow([cell(row[column]) for column in self.columns])
        with self.path.open("r+b" if text else "wb") as stream:
            if text and not text.endswith("\n"):
                kept = len(text[: text.rfind("\n") + 1].encode("utf-8"))
                LOG.warning("%s: a row cut while it was written is dropped", self.path)
                stream.truncate(kept)
            stream.seek(0, os.SEEK_END)
            stream.write(buffer.getvalue().encode("utf-8"))
            stream.flush()
            os.fsync(stream.fileno())


def cell(value: object) -> str:
    """Return ``value`` as a table writes it: ``true``/``false``, a float by ``repr``, NaN empty.

    Parameters
    ----------
    value : object
        A cell's value.

    Returns
    -------
    str
        Its text (a float's ``repr`` reads back exactly).
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "" if value != value else repr(value)  # NaN: an empty cell
    return str(value)
