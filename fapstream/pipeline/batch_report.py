"""What a batch did: each job's :class:`JobResult`, the :class:`BatchReport` of them all, its table and summary JSON.

Results are small and picklable (workers return them); paths inside the working folder are shown relative to it.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field

from ..util.atomic import atomic_path
from .config import Batch

SUMMARY_FORMAT = 1


@dataclass
class JobResult:
    """What one job did (small and picklable, returned by workers)."""

    index: int
    name: str
    status: str  # ok | failed | skipped
    input: str
    output: str | None
    export_meshes: str | None = None
    frames: int | None = None
    seconds: float = 0.0
    manifest: str | None = None
    error: str | None = None
    golden: dict | None = None  # CheckResult.to_json() of the job's golden check
    warnings: list[str] = field(default_factory=list)
    worker: str = ""

    @property
    def ok(self) -> bool:
        """True unless the job failed."""
        return self.status != "failed"

    @property
    def label(self) -> str:
        """``job 3 'name'``: how messages name the job."""
        return f"job {self.index} {self.name!r}"

    def message(self) -> str:
        """One line: the job, its input file unless the cause names it, and the cause (or the outcome)."""
        if self.status != "failed":
            return f"{self.label}: {self.status}"
        cause = self.error or "failed"
        where = "" if self.input in cause else f" ({show_path(self.input)})"
        return f"{self.label}{where}: {cause}"

    def golden_status(self) -> str:
        """pass, FAIL, updated, or - (no golden check)."""
        if not self.golden:
            return "-"
        return {"fail": "FAIL"}.get(self.golden["status"], self.golden["status"])


@dataclass
class BatchReport:
    """The outcome of :func:`~fapstream.pipeline.batch.run_batch`: one result per job, in job order."""

    batch: str
    executor: str
    parallel: int | None
    results: list[JobResult]
    seconds: float
    started: str
    scheduler: str | None = None

    @property
    def failed(self) -> list[JobResult]:
        """Results of the jobs that failed."""
        return [r for r in self.results if r.status == "failed"]

    @property
    def ok(self) -> bool:
        """True when no job failed."""
        return not self.failed

    def counts(self) -> dict:
        """Jobs per status."""
        out = {"ok": 0, "skipped": 0, "failed": 0}
        for r in self.results:
            out[r.status] = out.get(r.status, 0) + 1
        return out

    def to_json(self) -> dict:
        """The summary JSON (see docs/batch.md)."""
        return {"format": SUMMARY_FORMAT, "batch": os.path.abspath(self.batch), "executor": self.executor,
                "scheduler": self.scheduler, "parallel": self.parallel, "started": self.started,
                "seconds": round(self.seconds, 3), "counts": self.counts(), "ok": self.ok,
                "jobs": [_result_json(r) for r in self.results]}

    def table(self) -> str:
        """The summary table: job, status, golden, frames, seconds, output."""
        rows = [("#", "job", "status", "golden", "frames", "seconds", "output")]
        for r in self.results:
            rows.append((str(r.index), r.name, r.status if r.status != "failed" else "FAILED", r.golden_status(),
                         "-" if r.frames is None else str(r.frames), f"{r.seconds:.2f}",
                         show_path(r.output or r.export_meshes or "-")))
        widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
        right = {0, 4, 5}
        lines = ["  ".join(c.rjust(w) if i in right else c.ljust(w)
                           for i, (c, w) in enumerate(zip(row, widths, strict=True))).rstrip() for row in rows]
        return "\n".join(lines)


def _result_json(r: JobResult) -> dict:
    d = asdict(r)
    d["seconds"] = round(r.seconds, 3)
    return d


def show_path(path: str) -> str:
    """A path relative to the working folder when it is inside it (shorter tables and messages)."""
    if path in ("-", "") or not os.path.isabs(path):
        return path
    rel = os.path.relpath(path)
    return path if rel.startswith("..") else rel


def show_paths(text: str) -> str:
    """``text`` with absolute paths under the working folder shortened to relative ones."""
    cwd = os.getcwd().rstrip(os.sep) + os.sep
    return text.replace(cwd, "")


def default_summary_path(batch: Batch) -> str:
    """``<the outputs' common folder>/<batch file stem>.summary.json`` (beside the batch file if no output)."""
    stem = os.path.splitext(os.path.basename(batch.path))[0]
    folders = [os.path.dirname(os.path.abspath(t)) for j in batch.jobs
               for t in (j.output, j.options.export_meshes) if t]
    folder = os.path.commonpath(folders) if folders else os.path.dirname(os.path.abspath(batch.path))
    if folder == os.path.dirname(folder):  # the file-system root: outputs everywhere; keep it with the batch file
        folder = os.path.dirname(os.path.abspath(batch.path))
    return os.path.join(folder, f"{stem}.summary.json")


def write_summary(report: BatchReport, path: str) -> None:
    """Write the summary JSON atomically (creating its folder)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        json.dump(report.to_json(), fh, indent=2)
        fh.write("\n")
