"""Batches run in the test process: ``run_batch`` with each job run here, one after another (quick; the
process pool and dask are tested on their own)."""

import pytest

import fapstream.pipeline.batch as batch_module
from fapstream.pipeline.batch import run_batch, run_job


def run_here(batch, **kw):
    """run_batch with every job run in this process, one after another."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(batch_module, "run_local", _in_this_process)
        return run_batch(batch, executor="local", jobs=1, **kw)


def _in_this_process(specs, parallel, on_result, func=run_job):
    for spec in specs:
        on_result(func(spec))
