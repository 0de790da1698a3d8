"""The registry of dataset presets and splits — the single source of truth.

Every command that needs a preset (``generate``, the loaders, ``info``, the evaluator and
``report``) reads it from :data:`PRESETS`.  Names are versioned (``quick-v1``); the bare name
(``quick``) resolves to the newest version.  Changing what a preset generates means adding a new
version, never editing an old one.

Splits (paper §V-A):

* ``train`` — 2 robots, 3 blocks + 2 obstacles, sequences of 4–7 actions; its last
  ``val_fraction`` of NLPs (by index) form the validation part (same distribution);
* ``blocks`` — as ``train`` with 2 more blocks (+Blocks);
* ``robots`` — as ``train`` with 1 more robot (+Robots);
* ``actions`` — as ``train`` with sequences of 8–10 actions (+Actions);
* ``test`` — Train's distribution with its own instance seeds, held out from training and model
  selection (the paper's "Train Data" column; tables title it "Train").  Presets made before it
  (``quick-v1``–``quick-v5``, ``paper-v1``/``-v2``, ``tiny-v1``) have the first four splits only.

``SPLITS`` lists every split name; a split's position in it is the spawn key of its instance seeds
(:func:`fnlp_bench.data.generate.instance_seed`), so names are only ever appended.

The ``tiny`` preset (for tests) keeps the object and robot counts but shortens the sequences so
that a whole dataset takes seconds; it says so in its ``note``.  ``tiny-v2``'s train part (seed 0)
holds both classes (two of its four training NLPs have infeasible variables).
"""

from __future__ import annotations

import difflib
from dataclasses import asdict, dataclass

from fnlp_bench.errors import UserError
from fnlp_bench.core.sampling import matched_handover_weight

#: every split name; append only (a split's position is the spawn key of its instance seeds)
SPLITS = ("train", "blocks", "robots", "actions", "test")
#: how tables and figures title the splits (the paper's names; ``test`` is the held-out "Train" column)
SPLIT_TITLES: dict[str, str] = {"train": "Train", "blocks": "+Blocks", "robots": "+Robots", "actions": "+Actions",
                                "test": "Train"}


@dataclass(frozen=True)
class SplitSpec:
    """One split: how many NLPs, of which scene and sequence distribution."""

    n: int  #: number of NLPs
    robots: int = 2
    blocks: int = 3
    obstacles: int = 2
    length: tuple[int, int] = (4, 7)  #: inclusive range of sequence lengths
    #: robot bases: ``"slots"`` (fixed slots, jittered) or ``"random"`` (a random side and x per
    #: robot); see :func:`fnlp_bench.core.scene.random_scene`
    robot_layout: str = "slots"
    #: composition weight of handover moves (``fnlp_bench.core.sampling``; 1 = uniform compositions)
    handover_weight: float = 1.0
    #: grasp-mode mix of the sequences' picks and handovers, ``((verb, ((mode, weight), ...)), ...)``
    #: (:func:`fnlp_bench.core.sampling.draw_grasp_modes`); None = every grasp ``top`` (the draw of
    #: the presets made before grasp modes; left out of the config dict, as the other defaults are)
    grasp_modes: tuple[tuple[str, tuple[tuple[str, float], ...]], ...] | None = None

    def grasp_mix(self) -> dict | None:
        """:attr:`grasp_modes` as the sampler's ``{verb: {mode: weight}}`` (None stays None)."""
        return None if self.grasp_modes is None else {v: dict(m) for v, m in self.grasp_modes}


@dataclass(frozen=True)
class Preset:
    """A versioned dataset recipe (read by every command)."""

    name: str  #: versioned name, e.g. ``quick-v1``
    splits: dict[str, SplitSpec]
    shard_size: int = 8  #: NLPs per shard file (the unit of resumption and of parallel work)
    val_fraction: float = 0.2  #: share of ``train`` (last indices) used for validation
    max_mis: int = 10  #: conflicts enumerated per NLP
    budget_calls: int = 600  #: solver calls per NLP's enumeration (deterministic budget)
    restarts: int = 3  #: SLSQP restarts per verdict
    #: restarts of the enumeration's questions (``label_nlp(search_restarts=)``; None: its default,
    #: ``restarts - 1``).  Every MIS found is re-solved with ``restarts`` before it is kept either way.
    search_restarts: int | None = None
    #: MIS with more variables are re-solved with 10x the restarts and a fresh seed before they are
    #: kept (``label_nlp(recheck_larger_than=)``; None: its default, ``LARGE_MIS`` = 12; 0: every MIS)
    recheck_larger_than: int | None = None
    note: str = ""

    def split(self, name: str) -> SplitSpec:
        if name not in self.splits:
            raise UserError(f"preset {self.name} has no split {name!r}; use one of {', '.join(self.splits)}")
        return self.splits[name]

    def labelling_options(self) -> dict:
        """The keyword arguments of :func:`~fnlp_bench.conflicts.label_nlp` this preset labels with
        (all but the seed, which is the instance's): generation's, and validate's when it labels an
        NLP again."""
        return {"max_mis": self.max_mis, "budget_calls": self.budget_calls, "restarts": self.restarts,
                "search_restarts": self.search_restarts, "recheck_larger_than": self.recheck_larger_than}

    def n_val(self) -> int:
        return int(round(self.val_fraction * self.splits["train"].n))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["splits"] = {k: _split_dict(v) for k, v in self.splits.items()}
        for k in ("search_restarts", "recheck_larger_than"):
            if d[k] is None:  # left out: the configs of the presets made before the field stay
                del d[k]
        return d


def _split_dict(spec: SplitSpec) -> dict:
    # The default layout is left out, so the configs of the presets made before the field existed
    # (and the config.json of their datasets, checked on resume) stay what they were.
    d = asdict(spec)
    if d["robot_layout"] == "slots":
        del d["robot_layout"]
    if d["handover_weight"] == 1.0:
        del d["handover_weight"]
    if d["grasp_modes"] is None:
        del d["grasp_modes"]
    return d


def _standard(n_train: int, n_test: int, robot_layout: str = "slots",
              matched_handovers: bool = False, test: bool = False, grasp_modes=None,
              n_actions: int | None = None) -> dict[str, SplitSpec]:
    """The splits of paper §V-A.  ``matched_handovers``: +Actions draws its compositions with
    the weight that gives it Train's expected share of handover moves (0.190; uniform compositions
    give lengths 8-10 a share of 0.245), so that it differs from Train in length only.  ``test``:
    add the held-out ``test`` split (Train's distribution, ``n_test`` NLPs).  ``grasp_modes``: every
    split's grasp-mode mix (:attr:`SplitSpec.grasp_modes`).  ``n_actions``: the +Actions split's size
    (default ``n_test``; its NLPs cost about 8x a Train NLP to label)."""
    train_len, actions_len = (4, 7), (8, 10)
    w = matched_handover_weight(actions_len, train_len) if matched_handovers else 1.0
    splits = {"train": SplitSpec(n_train, length=train_len, robot_layout=robot_layout, grasp_modes=grasp_modes)}
    if test:
        splits["test"] = SplitSpec(n_test, length=train_len, robot_layout=robot_layout, grasp_modes=grasp_modes)
    splits.update({
        "blocks": SplitSpec(n_test, blocks=5, length=train_len, robot_layout=robot_layout, grasp_modes=grasp_modes),
        "robots": SplitSpec(n_test, robots=3, length=train_len, robot_layout=robot_layout, grasp_modes=grasp_modes),
        "actions": SplitSpec(n_test if n_actions is None else n_actions, length=actions_len,
                             robot_layout=robot_layout, handover_weight=w, grasp_modes=grasp_modes),
    })
    return splits


#: the grasp-mode mix of quick-v6 / paper-v3 (docs/formulation.md §3.3): picks from above, the gripper
#: turned either way; handovers received from above or from the side at either end of the object
GRASP_MIX_V6 = (("pick", (("top", 1.0), ("flip", 1.0))),
                ("handover", (("top", 1.0), ("side", 1.0), ("side-flip", 1.0))))

PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset("tiny-v1", {
            "train": SplitSpec(6, length=(2, 3)),
            "blocks": SplitSpec(3, blocks=5, length=(2, 3)),
            "robots": SplitSpec(3, robots=3, length=(2, 3)),
            "actions": SplitSpec(3, length=(4, 5)),
        }, shard_size=3, val_fraction=0.34, budget_calls=150,
            note="for tests: the splits' counts of robots and objects, but sequences shortened to 2-5 actions"),
        Preset("quick-v1", _standard(48, 10), shard_size=6, budget_calls=250,
               note="an end-to-end laptop run in minutes"),
        Preset("quick-v2", _standard(192, 32), shard_size=8, budget_calls=250,
               note="an end-to-end laptop run in minutes (4x quick-v1's train split, 3.2x its test splits: "
                    "affordable since labelling became ~3x faster)"),
        Preset("paper-v1", _standard(4800, 500), shard_size=16, budget_calls=800,
               note="paper scale: 4800 Train NLPs (as the paper), 500 per test split"),
        Preset("quick-v3", _standard(192, 64), shard_size=8, budget_calls=250,
               note="quick-v2 with test splits of 64 NLPs (32 moved infeasible accuracy by +-10 points); "
                    "its Train split and the first 32 NLPs of each test split are quick-v2's, byte for byte"),
        Preset("quick-v4", _standard(480, 64), shard_size=8, budget_calls=250,
               note="quick-v3 with a Train split of 480 NLPs (384 for training): the relative-geometry GNN "
                    "needs about that many to reach 90 % on both classes; its first 192 Train NLPs and its "
                    "test splits are quick-v3's, byte for byte"),
        Preset("quick-v5", _standard(480, 64, matched_handovers=True), shard_size=8, budget_calls=250,
               note="quick-v4 with a +Actions split whose share of handover moves is Train's (handovers are "
                    "almost always infeasible, and uniform compositions made them 1.3x more frequent per move "
                    "in 8-10 actions); Train, +Blocks and +Robots are quick-v4's, byte for byte"),
        Preset("paper-v2", _standard(4800, 500, matched_handovers=True), shard_size=16, budget_calls=800,
               note="paper-v1 with quick-v5's +Actions rule; Train, +Blocks and +Robots are paper-v1's, "
                    "byte for byte"),
        Preset("quick-randrobots-v1", _standard(384, 32, robot_layout="random"), shard_size=8, budget_calls=250,
               note="experimental: randomised robot bases (a random side of the table and x per robot, as the "
                    "paper randomises robot positions), 384 Train NLPs; +Robots tests one more robot, not an "
                    "unseen slot"),
        Preset("tiny-v2", {
            "train": SplitSpec(6, length=(3, 4)),
            "test": SplitSpec(3, length=(3, 4)),
            "blocks": SplitSpec(3, blocks=5, length=(2, 3)),
            "robots": SplitSpec(3, robots=3, length=(2, 3)),
            "actions": SplitSpec(3, length=(4, 5)),
        }, shard_size=3, val_fraction=0.34, budget_calls=150,
            note="for tests: tiny-v1 with a held-out test split and a Train split of 3-4 actions whose train "
                 "part holds infeasible variables (tiny-v1's held none)"),
        Preset("quick-v6", _standard(480, 128, matched_handovers=True, test=True, grasp_modes=GRASP_MIX_V6,
                                     n_actions=64), shard_size=8, budget_calls=250,
               note="quick-v5's recipe with grasp modes (GRASP_MIX_V6), a held-out test split (Train's "
                    "distribution, its own seeds) and test splits of 128 NLPs (+Actions: 64, whose NLPs cost "
                    "about 8x to label; leaderboard/quick-v6/NOTES.md)"),
        Preset("paper-v3", _standard(4800, 500, matched_handovers=True, test=True, grasp_modes=GRASP_MIX_V6), shard_size=16,
               budget_calls=800,
               note="paper-v2's recipe with grasp modes (GRASP_MIX_V6) and a held-out test split of 500 NLPs"),
        Preset("quick-v7", _standard(480, 128, matched_handovers=True, test=True, grasp_modes=GRASP_MIX_V6,
                                     n_actions=64), shard_size=8, budget_calls=250, search_restarts=1,
               recheck_larger_than=0,
               note="quick-v6's scenes and sequences, labelled faster and checked harder: one restart (the "
                    "NLP's initial values) per enumeration question (search_restarts=1; quick-v6: 2, the second "
                    "a staged start), and every MIS re-solved with 30 restarts and a fresh seed before it is "
                    "kept (recheck_larger_than=0; quick-v6: only MIS of more than 12 variables) "
                    "(leaderboard/quick-v7/NOTES.md)"),
        Preset("quick-v8", _standard(960, 128, matched_handovers=True, test=True, grasp_modes=GRASP_MIX_V6,
                                     n_actions=64), shard_size=8, budget_calls=250, search_restarts=1,
               recheck_larger_than=0,
               note="quick-v7 with a Train split of 960 NLPs (768 for training): the GNN is short of data at "
                    "384 (measured on a fresh Train draw, never a test split); its first 480 Train NLPs and its "
                    "test splits are quick-v7's, byte for byte (leaderboard/quick-v8/NOTES.md)"),
        Preset("paper-v4", _standard(4800, 500, matched_handovers=True, test=True, grasp_modes=GRASP_MIX_V6), shard_size=16,
               budget_calls=800, search_restarts=1, recheck_larger_than=0,
               note="paper-v3 with quick-v7's labelling (search_restarts=1, recheck_larger_than=0)"),
    )
}
ALIASES = {"tiny": "tiny-v2", "quick": "quick-v7", "paper": "paper-v4"}


def get_preset(name: str) -> Preset:
    """Preset by versioned name or alias; unknown names get a one-line error with a suggestion."""
    key = ALIASES.get(name, name)
    if key in PRESETS:
        return PRESETS[key]
    options = sorted(set(PRESETS) | set(ALIASES))
    hint = difflib.get_close_matches(name, options, n=1)
    raise UserError(f"unknown preset {name!r}" + (f"; did you mean {hint[0]!r}?" if hint else "")
                    + f" (known: {', '.join(options)})")
