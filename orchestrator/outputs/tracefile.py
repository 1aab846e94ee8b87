"""A run's trace on disk: trace.csv for small runs, trace.npz (columnar, binary) for large ones.

The trace is one row per recorded sample: sample, t, every follower's error, every agent's state
(docs/results.md). Written as CSV it costs about 19 bytes and a float-to-text conversion per value: at
N = 256 followers for 1000 samples, 14 MB and most of the writing time. So a trace of more than
CSV_LIMIT values (rows x columns) is written as trace.npz instead, unless asked otherwise
(`etswarm run --trace csv|npz|auto`), and `etswarm export DIR` writes the trace.csv it stands for, byte
for byte the file `--trace csv` would have written.

trace.npz holds, uncompressed (numpy.load reads it without etswarm):
    sample  int64 (rows)              t       float64 (rows): sample * dt
    errors  float64 (rows x F)        states  float64 (rows x A x n)
    followers, agents  int64          header  str (the CSV's column names)
"""
from __future__ import annotations

import io
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CSV_LIMIT = 250_000  # values: consensus_fixed (2001 x 14) and a 64-ring (1001 x 194) stay CSV; a 256-ring (1001 x 772) does not
FORMS = ("auto", "csv", "npz")
NAMES = {"csv": "trace.csv", "npz": "trace.npz"}


@dataclass(frozen=True)
class TraceTable:
    """A trace as read back: the CSV's header and one float row per recorded sample (sample and t first)."""

    header: list[str]
    data: np.ndarray  # rows x len(header)

    def column(self, name: str) -> np.ndarray:
        return self.data[:, self.header.index(name)]


def form_of(asked: str, rows: int, columns: int) -> str:
    if asked not in FORMS:
        raise ValueError(f"--trace {asked!r}: expected one of {', '.join(FORMS)}")
    if asked != "auto":
        return asked
    return "npz" if rows * columns > CSV_LIMIT else "csv"


def header(followers: list[int], agents: list[int], state_size: int) -> list[str]:
    return ["sample", "t"] + [f"error_{i}" for i in followers] + [f"x_{i}_{c}" for i in agents for c in range(state_size)]


def csv_lines(samples: list[int] | np.ndarray, t: np.ndarray, values: np.ndarray) -> Iterator[str]:
    """trace.csv's rows: each number as repr() writes it (the shortest text that reads back to the same float)."""
    r = float.__repr__
    for sample, time, row in zip(np.asarray(samples).tolist(), t.tolist(), values.tolist(), strict=True):
        yield f"{sample},{r(time)},{','.join(map(r, row))}\n"


def write_npz(path: Path, samples: list[int], t: np.ndarray, errors: np.ndarray, states: np.ndarray,
              followers: list[int], agents: list[int], names: list[str]) -> None:
    """Atomically (a temporary file renamed), like every file of a run, and byte for byte the same for
    the same trace: the archive's members carry a fixed date (numpy.savez stamps the current time)."""
    arrays = {"sample": np.asarray(samples, dtype=np.int64), "t": t, "errors": errors, "states": states,
              "followers": np.asarray(followers, dtype=np.int64), "agents": np.asarray(agents, dtype=np.int64), "header": np.array(names)}
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as z:
            for name, array in arrays.items():
                with z.open(zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0)), "w", force_zip64=True) as fh:
                    np.lib.format.write_array(fh, np.ascontiguousarray(array), allow_pickle=False)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def trace_path(run_dir: Path) -> Path | None:
    """The run's trace file (trace.npz when both are there: the CSV is then an export of it)."""
    for name in ("trace.npz", "trace.csv"):
        if (run_dir / name).is_file():
            return run_dir / name
    return None


def read(run_dir: Path) -> TraceTable:
    """The trace of a run folder, whichever form it was written in; ValueError (naming what is wrong)
    for a missing, cut or edited file."""
    path = trace_path(run_dir)
    if path is None:
        raise ValueError("no trace.csv or trace.npz")
    if path.suffix == ".csv":
        return _read_csv(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            names = [str(h) for h in z["header"]]
            samples, t, errors, states = z["sample"], z["t"], z["errors"], z["states"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path.name}: {exc}") from None
    rows = len(samples)
    if t.shape != (rows,) or errors.shape[0] != rows or states.shape[0] != rows:
        raise ValueError(f"{path.name}: {rows} samples but t {t.shape}, errors {errors.shape}, states {states.shape}")
    data = np.column_stack([samples.astype(float), t, errors, states.reshape(rows, -1)]) if rows else np.zeros((0, len(names)))
    if data.shape[1] != len(names):
        raise ValueError(f"{path.name}: {data.shape[1]} columns, the header {len(names)}")
    return TraceTable(names, data)


def _read_csv(path: Path) -> TraceTable:
    import csv

    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ValueError(f"{path.name} is empty")
    names = rows[0]
    short = next((n for n, r in enumerate(rows[1:], start=2) if len(r) != len(names)), None)
    if short is not None:
        raise ValueError(f"line {short} has {len(rows[short - 1])} values, the header {len(names)}")
    data = np.array([[float(v) for v in r] for r in rows[1:]]) if len(rows) > 1 else np.zeros((0, len(names)))
    return TraceTable(names, data)


def export_csv(run_dir: Path) -> Path:
    """Write run_dir/trace.csv from its trace.npz: the file `--trace csv` would have written."""
    from etswarm.orchestrator.outputs.record import write_atomic

    path = run_dir / "trace.npz"
    if not path.is_file():
        raise ValueError(f"no trace.npz in {run_dir} (a run's trace is CSV already below {CSV_LIMIT:,} values)")
    with np.load(path, allow_pickle=False) as z:
        names = [str(h) for h in z["header"]]
        samples, t, errors, states = z["sample"], z["t"], z["errors"], z["states"]
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    values = np.column_stack([errors, states.reshape(len(samples), -1)]) if len(samples) else np.zeros((0, len(names) - 2))
    write_atomic(run_dir / "trace.csv", buf.getvalue() + "".join(csv_lines(samples, t, values)))
    return run_dir / "trace.csv"
