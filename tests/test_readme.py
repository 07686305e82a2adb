"""The README's Python examples run as written (one namespace, in order)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from tests.helpers import ROOT


def test_the_readme_python_blocks_run():
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert len(blocks) >= 2
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 (our own README)
    result, task = namespace["result"], namespace["task"]
    assert result.joints.q.shape == (task.t.size, 4) and abs(result.errors[-1, :3]).max() < 1e-3
    assert namespace["problem"].A.shape == (4, 4)
    log, qp, scara = namespace["log"], namespace["qp"], namespace["scara"]
    assert log.xc[-1, 3] == pytest.approx(5.0, rel=0.02)  # m_l4 found: 1 kg + the 4 kg payload
    assert (abs(qp.u) <= scara.limits.tau_max).all()
    run, x_free, field = namespace["run"], namespace["x_free"], namespace["field"]
    x = scara.fk(run.joints.q)[:, :2, 3]
    assert abs(x - x_free).max() < 2e-3 and np.linalg.norm(x[-1] - field.minimum(field.goal_center)) < 1e-2
