"""A result folder reads back what write_results wrote: the summary, and each series by
column name to the 9 digits it keeps."""

from __future__ import annotations

import numpy as np
import pytest

from tests.helpers import PROBLEMS
from workbench.errors import WorkbenchError
from workbench.results import ResultFolder
from workbench.solve import execute, read, write


def test_a_result_folder_reads_back_its_summary_and_series(tmp_path):
    job = read(PROBLEMS / "clik-inverse.toml")
    result = execute(job)
    summary = write(result, job, tmp_path / "r", plots=False)
    back = ResultFolder.from_folder(tmp_path / "r")
    assert back.summary == summary
    written = result.stages["ik"].series["ik.csv"]
    columns = back.series("ik.csv", ("t", "q1"))
    assert list(columns) == list(written.columns)
    for i, name in enumerate(written.columns):
        assert np.allclose(columns[name], written.data[:, i], rtol=1e-8, atol=1e-12), name
    assert back.metric("ik.max_position_error_m") == summary["ik"]["max_position_error_m"]
    with pytest.raises(KeyError, match="has no ik.nosuch"):
        back.metric("ik.nosuch")
    with pytest.raises(WorkbenchError, match="lacks the columns zz"):
        back.series("ik.csv", ("zz",))
    assert back.has("ik.csv") and not back.has("sim.csv")
    with pytest.raises(WorkbenchError, match="not a result folder"):
        ResultFolder.from_folder(tmp_path)
