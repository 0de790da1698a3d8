"""The solver refuses a reduced problem beyond core.limits.MAX_SOLVER_CELLS (a one-line UserError)."""

from __future__ import annotations

import numpy as np
import pytest

from fnlp_bench.core import limits as lim
from fnlp_bench.core.sampling import instance
from fnlp_bench.errors import UserError
from fnlp_bench.nlp import build_nlp
from fnlp_bench.solve import solve


def test_solver_problem_size_is_bounded(monkeypatch):
    nlp = build_nlp(*instance(np.random.default_rng(3), length=4))  # the CLI's `solve --seed 3 --actions-len 4`
    assert solve(nlp).feasible
    monkeypatch.setattr(lim, "MAX_SOLVER_CELLS", 100)
    with pytest.raises(UserError, match=r"the solver's problem has \d+ free scalars x \d+ rows, more than the "
                                        r"workspace's limit of 100 \(core\.limits\.MAX_SOLVER_CELLS"):
        solve(nlp)
