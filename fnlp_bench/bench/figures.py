"""The report's figures (matplotlib; PNG at :data:`FIGURE_DPI`, or PDF / SVG): accuracy bars, a
Factored-NLP graph, scene renders.

* :func:`accuracy_figure` / :func:`plot_accuracy`: Table I as grouped bars (mean ± std over
  seeds; the seeds per model in the legend, the 90 % target as a dashed line);
* :func:`nlp_figure` / :func:`draw_nlp`: a Factored-NLP drawn like the paper's Fig. 1, with a
  model's predicted conflict; :func:`draw_fig1` picks the NLP and the GNN predictions for the report;
* :func:`scenes_figure` / :func:`render_scenes`: Fig. 4-style PyBullet renders of each split's
  first scene, robots and objects labelled.

The ``*_figure`` functions return a :class:`matplotlib.figure.Figure` (constrained layout: titles
and legends inside the canvas) for inspection; the others save it, in the format of the path's
suffix (:data:`FIGURE_FORMATS`).  matplotlib is imported by the first function that draws: it is
slow to import and the tables need none of it.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from fnlp_bench.bench.evaluator import predict, predicted_components
from fnlp_bench.bench.leaderboard import (
    MODEL_TITLES, SPLIT_TITLES, aggregate, model_order, split_order, split_title, table_splits,
)
from fnlp_bench.core import Scene
from fnlp_bench.core.world import IMAGE_FORMATS, BulletWorld, axes_labels, image_format, write_image
from fnlp_bench.data import dataset_splits, iter_records
from fnlp_bench.learn import load_model
from fnlp_bench.nlp import COLOURS, EDGE_ARITY

__all__ = ["CONSTRAINT_PALETTE", "FIGURE_DPI", "FIGURE_FORMATS", "TARGET_ACCURACY", "accuracy_figure", "plot_accuracy",
           "nlp_figure", "draw_nlp", "draw_fig1", "scenes_figure", "render_scenes"]

#: Colours of the non-unary constraint types in :func:`draw_nlp` (the registry's ``colour``; others: grey).
CONSTRAINT_PALETTE: dict[str, str] = {t: COLOURS[t] for t in EDGE_ARITY}

#: Resolution of the PNG figures (dots per inch); PDF / SVG are vector (renders embedded as images).
FIGURE_DPI = 200

#: File formats of the figures (``report --format``).
FIGURE_FORMATS: tuple[str, ...] = IMAGE_FORMATS

#: The accuracy target drawn on :func:`accuracy_figure` (%, both classes; README's Table I claim).
TARGET_ACCURACY = 90.0


def _figure(**kw: Any):
    """A bare :class:`~matplotlib.figure.Figure` (no pyplot state) with constrained layout."""
    from matplotlib.figure import Figure  # lazy: slow to import, only the figures need it

    return Figure(layout="constrained", **kw)


def _seed_text(k: int) -> str:
    return f"{k} seed" + ("" if k == 1 else "s")


def accuracy_figure(records_or_rows: Sequence[Mapping]):
    """Grouped bars: per split (groups) and model (bars), accuracy on infeasible variables (left)
    and feasible variables (right), mean ± std over seeds, the number of seeds per model in the
    legend (and in the title when all models have the same), the :data:`TARGET_ACCURACY` line.
    Takes records or :func:`aggregate` rows; with several datasets only the one with the most
    rows is drawn.  Returns the figure."""
    rows = list(records_or_rows)
    if rows and "table" not in rows[0]:
        rows = aggregate(rows)
    rows = [r for r in rows if r["table"] == "table1"]
    if rows:
        counts: dict[str, int] = {}
        for r in rows:
            counts[r["dataset_sha256"]] = counts.get(r["dataset_sha256"], 0) + 1
        sha = max(counts, key=counts.get)
        rows = [r for r in rows if r["dataset_sha256"] == sha]
    models = model_order(r["model"] for r in rows)
    splits = table_splits(r["split"] for r in rows)  # the held-out test split is the Train column
    idx = {(r["model"], r["split"], r["metric"]): r for r in rows}
    seeds = {m: len({k for r in rows if r["model"] == m and r["split"] in splits for k in r["seeds"]})
             for m in models}
    fig = _figure(figsize=(10, 4.4))
    axes = fig.subplots(1, 2, sharey=True)
    width = 0.8 / max(1, len(models))
    x = np.arange(len(splits))
    for ax, metric, title in zip(axes, ("acc_infeasible", "acc_feasible"),
                                 ("infeasible variables (y=0)", "feasible variables (y=1)")):
        for k, m in enumerate(models):
            means = [idx.get((m, s, metric), {}).get("mean") for s in splits]
            stds = [idx.get((m, s, metric), {}).get("std") for s in splits]
            mv = [100 * v if v is not None else np.nan for v in means]
            sv = [100 * v if v is not None else 0.0 for v in stds]
            ax.bar(x + (k - (len(models) - 1) / 2) * width, mv, width, yerr=sv, capsize=3,
                   label=f"{MODEL_TITLES.get(m, m)} ({_seed_text(seeds[m])})")
        ax.axhline(TARGET_ACCURACY, color="0.15", ls="--", lw=1.0, zorder=3,
                   label=f"{TARGET_ACCURACY:g} % target")
        ax.set_xticks(x, [split_title(s, splits) for s in splits])
        ax.set_xlim(-0.5, len(splits) - 0.5)
        ax.set_title(f"accuracy on {title}")
        ax.set_ylim(0, 105)
        ax.set_yticks(range(0, 101, 20))
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("accuracy (%)")
    over = f"over {_seed_text(next(iter(seeds.values())))}" if len(set(seeds.values())) == 1 else \
        "over seeds (per model in the legend)"
    name = f" on {rows[0]['dataset']}" if rows else ""
    fig.suptitle(f"Table I{name}: mean ± std {over}")
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=8, frameon=False)
    return fig


def plot_accuracy(records_or_rows: Sequence[Mapping], path: Path | str) -> Path:
    """Save :func:`accuracy_figure` to ``path`` (format from the suffix); returns the path."""
    return _save_figure(accuracy_figure(records_or_rows), path)


def _save_figure(fig, path: Path | str, dpi: int = FIGURE_DPI) -> Path:
    """Write ``fig`` to ``path`` (parents created; format from the suffix, :data:`FIGURE_FORMATS`,
    no time stamp in PDF / SVG) and close it if pyplot holds it; returns the path."""
    p = Path(path)
    fmt = image_format(p)
    p.parent.mkdir(parents=True, exist_ok=True)
    meta = {"CreationDate": None} if fmt == "pdf" else {"Date": None} if fmt == "svg" else None
    import matplotlib  # lazy: see _figure

    with matplotlib.rc_context({"svg.fonttype": "none", "pdf.fonttype": 42, "svg.hashsalt": "fnlp-bench"}):
        fig.savefig(p, dpi=dpi, format=fmt, metadata=meta)
    return p


def _entity_rows(variables: Mapping[str, Sequence]) -> list[tuple[str, str]]:
    rows: list[tuple[str, str]] = []
    for kind, ent in zip(variables["kind"], variables["entity"]):
        if (kind, ent) not in rows:
            rows.append((kind, ent))
    rank = {"q": 0, "A": 1, "a": 2}
    robots = sorted({e for k, e in rows if k == "q"})
    objs = [e for k, e in rows if k == "A"]
    return [("q", r) for r in robots] + [(k, o) for o in objs for k in ("A", "a") if (k, o) in rows] + \
        sorted((r for r in rows if r[0] not in rank), key=str)


def nlp_figure(record: Mapping, y_pred: Sequence[float] | None = None, threshold: float = 0.5,
               title: str | None = None):
    """A Factored-NLP drawn like the paper's Fig. 1 from a stored record (``variables``,
    ``constraints``, ``mis``): variables are circles at (keyframe column, entity row); non-unary
    constraints are small squares (coloured by type) joined to their variables; the predicted
    conflict -- the connected component of ``G[{i : y_pred_i < threshold}]`` that contains a
    true MIS -- is filled red, other predicted-infeasible variables light red, and the
    variables of the true MIS (the first stored one) are outlined in black.  The title (default:
    the NLP's id and actions) is wrapped to the figure's width.  Returns the figure."""
    from matplotlib.lines import Line2D  # lazy: matplotlib (see _figure)
    from matplotlib.patches import Patch  # lazy: matplotlib

    V = record["variables"]
    C = record["constraints"]
    n = len(V["name"])
    rows = _entity_rows(V)
    row_of = {r: i for i, r in enumerate(rows)}
    pos = np.array([[float(t), -float(row_of[(k, e)])] for k, e, t in zip(V["kind"], V["entity"], V["t"])])
    mis = [frozenset(int(v) for v in m) for m in record.get("mis", [])]
    true_mis = mis[0] if mis else frozenset()
    edges = [list(map(int, vs)) for vs in C["variables"] if len(vs) > 1]
    types = [t for t, vs in zip(C["type"], C["variables"]) if len(vs) > 1]
    red, light = frozenset(), frozenset()
    if y_pred is not None:
        y_pred = np.asarray(y_pred, dtype=float)
        comps = predicted_components(y_pred, edges, threshold)
        hit = [c for c in comps if any(m <= c for m in mis)]
        red = frozenset().union(*hit) if hit else frozenset()
        light = frozenset(int(i) for i in np.flatnonzero(y_pred < threshold)) - red
    n_t = int(max(V["t"])) + 1 if n else 1
    fig = _figure(figsize=(1.3 + 1.1 * n_t + 2.2, 1.2 + 0.42 * len(rows)))  # + 2.2 in: the legend
    ax = fig.subplots()
    palette = CONSTRAINT_PALETTE
    rng = np.random.default_rng(0)
    for vs, typ in zip(edges, types):
        c = pos[vs].mean(axis=0) + rng.uniform(-0.18, 0.18, 2) * np.array([1.0, 0.6])
        if np.ptp(pos[vs][:, 0]) == 0:  # all in one keyframe: push the square right of the column
            c[0] += 0.25 + rng.uniform(0, 0.15)
        in_red = all(v in red for v in vs)
        for v in vs:
            ax.plot([c[0], pos[v, 0]], [c[1], pos[v, 1]], color="red" if in_red else "0.6",
                    lw=1.0 if in_red else 0.4, alpha=0.9 if in_red else 0.6, zorder=1)
        ax.scatter([c[0]], [c[1]], marker="s", s=14, color=palette.get(typ, "0.3"), zorder=2)
    face = ["red" if i in red else ("mistyrose" if i in light else "white") for i in range(n)]
    edge = ["black" if i in true_mis else "0.4" for i in range(n)]
    lw = [2.2 if i in true_mis else 0.8 for i in range(n)]
    ax.scatter(pos[:, 0], pos[:, 1], s=170, c=face, edgecolors=edge, linewidths=lw, zorder=3)
    ax.set_yticks([-i for i in range(len(rows))], [f"{k}[{e}]" for k, e in rows])
    ax.set_xticks(range(n_t), [f"t={t}" for t in range(n_t)])
    ax.set_xlim(-0.6, n_t - 0.2)
    for s in ("top", "right"):
        ax.spines[s].set_visible(False)
    handles = [Line2D([], [], marker="s", ls="", color=c, label=t) for t, c in palette.items() if t in set(types)]
    handles += [Patch(facecolor="red", edgecolor="0.4", label="predicted conflict (ŷ<0.5, ⊇ MIS)"),
                Patch(facecolor="mistyrose", edgecolor="0.4", label="other ŷ<0.5"),
                Patch(facecolor="white", edgecolor="black", linewidth=2.2, label="true MIS")]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    acts = record.get("actions") or []
    text = title or f"{record.get('nlp_id', '')}: " + "; ".join(acts)
    fig.suptitle(textwrap.fill(text, width=int(fig.get_figwidth() * 13)), fontsize=9)  # ~13 characters per inch
    return fig


def draw_nlp(record: Mapping, path: Path | str, y_pred: Sequence[float] | None = None,
             threshold: float = 0.5, title: str | None = None) -> Path:
    """Save :func:`nlp_figure` to ``path`` (format from the suffix); returns the path."""
    return _save_figure(nlp_figure(record, y_pred, threshold, title), path)


def scenes_figure(panels: Mapping[str, tuple[np.ndarray, Sequence[tuple[str, float, float]]]]):
    """Renders side by side: ``panels`` maps a split (its title from ``SPLIT_TITLES``) to an RGB
    image and its labels ``(name, u, v)`` (drawn as vector text, see
    :func:`~fnlp_bench.core.world.axes_labels`).  Returns the figure."""
    keys = list(panels)
    h, w = next(iter(panels.values()))[0].shape[:2] if keys else (3, 4)
    fig = _figure(figsize=(4 * max(1, len(keys)), 4 * h / w + 0.5))  # width-bound panels: room for the titles
    axes = fig.subplots(1, max(1, len(keys)), squeeze=False)[0]
    for ax, k in zip(axes, keys):
        rgb, labels = panels[k]
        ax.imshow(rgb)
        axes_labels(ax, labels, fontsize=6.5)
        ax.set_title(SPLIT_TITLES.get(k, k))
        ax.axis("off")
    return fig


def render_scenes(data_dir: Path | str, out_dir: Path | str, splits: Sequence[str] = ("train", "blocks", "robots"),
                  width: int = 800, height: int = 600, fmt: str = "png", labels: bool = True) -> dict[str, str]:
    """Fig. 4-style renders: the first NLP's scene of each split (those present) to
    ``scene_<split>.<fmt>`` (robots at home, objects at their start poses; labelled unless
    ``labels`` is false) and all of them side by side in ``fig4_scenes.<fmt>``
    (:func:`scenes_figure`).  Returns ``{name without suffix: path}``."""
    fmt = image_format("", fmt)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    have = set(dataset_splits(data_dir))
    paths: dict[str, str] = {}
    panels: dict[str, tuple[np.ndarray, list]] = {}
    for s in splits:
        if s not in have:
            continue
        rec = next(iter_records(data_dir, s), None)
        if rec is None:
            continue
        with BulletWorld(Scene.from_json(rec["scene_json"])) as w:
            rgb, marks = w.snapshot(width, height)
        marks = marks if labels else []
        paths[f"scene_{s}"] = str(write_image(out / f"scene_{s}.{fmt}", rgb, marks, fmt))
        panels[s] = (rgb, marks)
    if panels:
        paths["fig4_scenes"] = str(_save_figure(scenes_figure(panels), out / f"fig4_scenes.{fmt}"))
    return paths


def draw_fig1(records: Sequence[Mapping], data_dir: Path, out: Path, fmt: str = "png") -> str | None:
    """Fig. 1 (``<out>/fnlp_graph.<fmt>``) for the first infeasible NLP (with a stored MIS) of the
    first split that has one (test, train, blocks, robots, actions), with the first GNN run's predictions."""
    rec = None
    for split in split_order(dataset_splits(data_dir)):
        rec = next((r for r in iter_records(data_dir, split) if not r["feasible"] and len(r["mis"])), None)
        if rec is not None:
            break
    if rec is None:
        return None
    y_pred = None
    gnn = [r for r in records if r.get("model") == "gnn" and Path(r.get("run_dir", "")).is_dir()]
    if gnn:
        try:
            model, config = load_model(gnn[0]["run_dir"])
            y_pred = predict(model, config, data_dir, rec["split"]).get(rec["nlp_id"])
        except Exception:  # noqa: BLE001 - a figure without predictions beats no figure
            y_pred = None
    return str(draw_nlp(rec, Path(out) / f"fnlp_graph.{image_format('', fmt)}", y_pred))
