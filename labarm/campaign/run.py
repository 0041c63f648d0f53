"""run_campaign: trial specs through an executor into results.jsonl, skipping finished seeds."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from labarm.campaign.results import ResultsFile, read_rows
from labarm.campaign.trial import error_row, run_trial

__all__ = ["run_campaign"]


def run_campaign(specs: Sequence, executor, results_path: str | Path, *, trial_fn: Callable = run_trial, on_row: Callable[[dict], None] | None = None) -> list[dict]:
    """Run every spec whose seed has no row in ``results_path`` yet; append each row as it
    comes (whole or absent); returns all rows of the file (earlier ones included).
    ``on_row(row)`` after each append (progress). A KeyboardInterrupt (SIGINT/SIGTERM in
    the caller) stops the executor at once: the trials in flight are lost, the rows written
    stay."""
    done = {r["seed"] for r in read_rows(results_path)}
    todo = [s for s in specs if s.seed not in done]
    with ResultsFile(results_path) as out:
        try:
            for row in executor.map(trial_fn, todo, on_error=error_row):
                out.append(row)
                if on_row is not None:
                    on_row(row)
        finally:
            executor.shutdown()
    return read_rows(results_path)
