"""Conflict-driven task-and-motion planning with learned conflict extraction (paper §V-E): the
candidate search (:mod:`~fnlp_bench.plan.search`), the conflict database and its sound equivalence
(:mod:`~fnlp_bench.plan.conflictdb`), the planner (:mod:`~fnlp_bench.plan.planner`), a trained GNN
on in-memory NLPs (:mod:`~fnlp_bench.plan.scoring`, imported on use: it loads torch) and the
versioned planning problem sets (:mod:`~fnlp_bench.plan.problems`).  Reads errors, core, nlp,
solve, conflicts and learn.
"""

from __future__ import annotations

from fnlp_bench.plan.conflictdb import ConflictDB, Pattern, PrefixIndex, pattern_of
from fnlp_bench.plan.planner import (GNN_METHODS, PLANNER_METHODS, PLANNER_OPTIONS, PRUNED_CHECK_RESTARTS, RECHECK_RESTARTS,
                                     VERIFY_RESTARTS, PlanResult, plan,
                                     planner_method, planner_options, recheck_conflicts, stored_conflicts,
                                     verify_pruned)
from fnlp_bench.plan.search import CandidateSearch, actions_from, lower_bound

__all__ = ["plan", "PlanResult", "PLANNER_METHODS", "GNN_METHODS", "PLANNER_OPTIONS", "planner_options", "planner_method", "verify_pruned",
           "recheck_conflicts", "stored_conflicts", "RECHECK_RESTARTS", "VERIFY_RESTARTS", "PRUNED_CHECK_RESTARTS",
           "ConflictDB", "Pattern", "PrefixIndex", "pattern_of", "CandidateSearch", "actions_from", "lower_bound"]
