"""Learning which variables of a Factored NLP are feasible: the torch stage of the pipeline.

The graphs of a split from its HDF5 cache (:mod:`~fnlp_bench.learn.dataset`), training-time
augmentations (:mod:`~fnlp_bench.learn.augment`, :mod:`~fnlp_bench.learn.sub_nlp`), the models and
their inputs (:mod:`~fnlp_bench.learn.gnn` with :mod:`~fnlp_bench.learn.geometry` and
:mod:`~fnlp_bench.learn.edge_types`; :mod:`~fnlp_bench.learn.mlp` with
:mod:`~fnlp_bench.learn.encodings`), the one registry of models (:mod:`~fnlp_bench.learn.registry`),
the training config and each model's defaults (:mod:`~fnlp_bench.learn.config`), the in-memory data
of a split and how a batch reaches a model (:mod:`~fnlp_bench.learn.sources`), the training loop
(:mod:`~fnlp_bench.learn.train`), run directories (:mod:`~fnlp_bench.learn.checkpoint`) and Optuna
tuning (:mod:`~fnlp_bench.learn.tune`); the PyTorch Geometric adapter, an optional extra
(:mod:`~fnlp_bench.learn.pyg`).  Reads :mod:`fnlp_bench.core`, :mod:`fnlp_bench.nlp` and
:mod:`fnlp_bench.data`; imports torch at module top (the CLI imports this subpackage lazily).
"""

from __future__ import annotations

from fnlp_bench.learn.augment import (
    AUGMENTATIONS, NEEDS_SUB_NLP_INFO, add_idle_objects, add_idle_robots, half_turn_augment, idle_entities_augment,
    idle_robot_augment, se2_augment, se2_transform, sub_nlp_augment,
)
from fnlp_bench.learn.checkpoint import (
    CONFIG_NAME, METRICS_NAME, WEIGHTS_NAME, check_run_data, load_model, prepare_run_dir, run_data, save_run,
)
from fnlp_bench.learn.config import DATASET_DEFAULTS, TrainConfig, default_augment, default_config, default_geometry
from fnlp_bench.learn.dataset import FNLPDataset, Graph, GraphBatch, collate_graphs
from fnlp_bench.learn.edge_types import CONSTRAINT_SUBTYPES, EDGE_ARITY, SUBTYPE_EDGE_ARITY, edge_key
from fnlp_bench.learn.encodings import (
    ACTION_DIM, ENTITY_DIM, MAX_ACTIONS, MAX_OBJECTS, MAX_ROBOTS, MAX_TABLES, SCENE_DIM, VERBS, Z_TILDE_DIM,
    entity_descriptor, mlp_inputs,
)
from fnlp_bench.learn.geometry import GEOMETRY_MODES, PAIR_DIM, pair_geometry, planar_poses
from fnlp_bench.learn.gnn import GNN
from fnlp_bench.learn.layers import count_parameters
from fnlp_bench.learn.mlp import MLP, MLPBatch, MLPData, MLPSeq
from fnlp_bench.learn.pyg import PYG_SUBTYPES, VARIABLE_NODE, FNLPPyGDataset, pyg_metadata, to_pyg
from fnlp_bench.learn.registry import MODEL_NAMES, MODELS, build_model, model_key
from fnlp_bench.learn.sources import forward, load_source, split_train_val, to_device
from fnlp_bench.learn.sub_nlp import SubNLPInfo, load_sub_nlp_info, restrict_sub_nlps, sub_nlp_info
from fnlp_bench.learn.train import train, weighted_bce
from fnlp_bench.learn.tune import tune

__all__ = [
    # graphs of a split
    "Graph", "GraphBatch", "FNLPDataset", "collate_graphs",
    # augmentations
    "AUGMENTATIONS", "NEEDS_SUB_NLP_INFO", "se2_transform", "se2_augment", "half_turn_augment", "add_idle_robots",
    "add_idle_objects", "idle_robot_augment", "idle_entities_augment", "sub_nlp_augment",
    "SubNLPInfo", "load_sub_nlp_info", "sub_nlp_info", "restrict_sub_nlps",
    # models
    "MODELS", "MODEL_NAMES", "model_key", "build_model", "count_parameters",
    "GNN", "EDGE_ARITY", "CONSTRAINT_SUBTYPES", "SUBTYPE_EDGE_ARITY", "edge_key",
    "GEOMETRY_MODES", "PAIR_DIM", "planar_poses", "pair_geometry",
    "MLP", "MLPSeq", "MLPData", "MLPBatch", "mlp_inputs", "entity_descriptor",
    "ENTITY_DIM", "ACTION_DIM", "SCENE_DIM", "Z_TILDE_DIM", "MAX_OBJECTS", "MAX_ROBOTS", "MAX_TABLES", "MAX_ACTIONS",
    "VERBS",
    # training
    "TrainConfig", "default_config", "default_augment", "default_geometry", "DATASET_DEFAULTS",
    "load_source", "split_train_val", "forward", "to_device", "train", "weighted_bce", "tune",
    # run directories
    "CONFIG_NAME", "WEIGHTS_NAME", "METRICS_NAME", "save_run", "load_model", "prepare_run_dir", "run_data",
    "check_run_data",
    # PyTorch Geometric adapter (optional extra; torch_geometric imported on first use)
    "to_pyg", "FNLPPyGDataset", "pyg_metadata", "PYG_SUBTYPES", "VARIABLE_NODE",
]
