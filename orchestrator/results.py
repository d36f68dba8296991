"""The one results table: signals on a time grid, by name.

The master records into it (names `instance.variable`), the validation keeps its inputs and
references in it (names of one FMU's variables), the report and the plots read it.

Two CSV forms, both `time` first and both reading back as the same doubles:
`to_csv`/`from_csv` (a file, `%.17g`: what `spacerobot run` writes) and
`csv_text`/`parse_csv` (text, `repr`: the shortest text that reads back as the same double,
what the validation files inside every FMU hold).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

import numpy as np

__all__ = ["Results"]


@dataclass
class Results:
    """Recorded trajectories, the one results table of the master and the validation.

    Parameters
    ----------
    names : list of str
        The column names (`instance.variable` for a co-simulation).
    time : ndarray, shape (n,)
        The sample times, s.
    values : ndarray, shape (n, m)
        One column per name.
    metadata : dict
        What was run (orchestrator/runs.py `run_scenario` writes it as `<stem>.json`).
    """

    names: List[str]
    time: np.ndarray
    values: np.ndarray
    metadata: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self.names:
            raise KeyError(f"{name!r} was not recorded (recorded: {', '.join(self.names[:8])}"
                           f"{', ...' if len(self.names) > 8 else ''})")
        return self.values[:, self.names.index(name)]

    def to_dataframe(self):
        """A pandas DataFrame: one column per name, indexed by `time` (s)."""
        import pandas as pd
        return pd.DataFrame(self.values, index=pd.Index(self.time, name="time"), columns=list(self.names))

    def to_csv(self, path):
        """Write the table as CSV (`time` first, %.17g: round-trips the doubles)."""
        header = "time," + ",".join(self.names)
        np.savetxt(path, np.column_stack([self.time, self.values]), delimiter=",", header=header,
                   comments="", fmt="%.17g")

    @classmethod
    def from_csv(cls, path) -> "Results":
        """The table `to_csv` wrote."""
        with open(path) as f:
            names = f.readline().strip().split(",")[1:]
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        return cls(names, data[:, 0], data[:, 1:])

    def csv_text(self) -> str:
        """`time` first, every value as repr (round-trips the double exactly)."""
        lines = [",".join(["time"] + self.names)]
        for t, row in zip(self.time, self.values):
            lines.append(",".join([repr(float(t))] + [repr(float(v)) for v in row]))
        return "\n".join(lines) + "\n"

    @classmethod
    def parse_csv(cls, text: str, origin: str) -> "Results":
        """The table in `text` (`time` first); a ValueError naming `origin` if it is not one."""
        lines = [line for line in text.splitlines() if line.strip()]
        if not lines or lines[0].split(",")[0].strip() != "time":
            raise ValueError(f"{origin}: not a reference table (the first column must be 'time')")
        names = [n.strip() for n in lines[0].split(",")[1:]]
        try:
            data = np.array([[float(x) for x in line.split(",")] for line in lines[1:]], dtype=float)
        except ValueError as exc:
            raise ValueError(f"{origin}: unreadable value ({exc})") from None
        data = data.reshape(len(lines) - 1, len(names) + 1)
        return cls(names, data[:, 0], data[:, 1:])
