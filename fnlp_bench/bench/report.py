"""``fnlp-bench report``: a leaderboard folder's tables (I-III) and figures, in one call.

Layout of a leaderboard directory (``reproduce`` writes ``leaderboard/<dataset>``)::

    runs/<model>-seed<k>-<dataset sha256[:8]>.json   one record per trained run (leaderboard.write_record)
    table3.json                                       optional, a fnlp_bench.bench.table3.run_table3 result
    tamp.md / tamp.csv / tamp.json                    optional, the planner table (bench.tamp; linked)
    table1.md / table1.csv, table2.md / .csv, table3.md / .csv            (tables.build_tables)
    figures/accuracy.png, figures/scene_<split>.png, figures/fig4_scenes.png,
    figures/fnlp_graph.png                            (figures, via report; .pdf / .svg with fmt)

Records and their aggregation live in :mod:`fnlp_bench.bench.leaderboard`, the Markdown / CSV
writers in :mod:`fnlp_bench.bench.tables`, the plots in :mod:`fnlp_bench.bench.figures` and the
paper's numbers in :mod:`fnlp_bench.bench.paper`.
"""

from __future__ import annotations

from pathlib import Path

from fnlp_bench.bench.figures import draw_fig1, plot_accuracy, render_scenes
from fnlp_bench.core.world import image_format
from fnlp_bench.bench.leaderboard import aggregate, load_records
from fnlp_bench.bench.tables import build_tables

__all__ = ["report"]


def report(leaderboard_dir: Path | str = "leaderboard", data_dir: Path | str | None = None,
           fmt: str = "png") -> dict[str, str]:
    """Tables (:func:`build_tables`, into ``leaderboard_dir``) and figures (into
    ``<leaderboard_dir>/figures/``, as ``fmt``: png | pdf | svg): ``accuracy.<fmt>`` always; with
    a dataset (``data_dir``, else the records' own ``data_dir`` if it still exists) also the
    scene renders and ``fnlp_graph.<fmt>``.  Returns ``{name: path}`` of everything written."""
    fmt = image_format("", fmt)
    lb = Path(leaderboard_dir)
    paths = build_tables(lb, lb)
    if (lb / "tamp.json").is_file() and (lb / "tamp.md").is_file():  # the planner table (bench.tamp)
        paths["tamp.md"] = str(lb / "tamp.md")
    records = load_records(lb)
    figs = lb / "figures"
    paths[f"accuracy.{fmt}"] = str(plot_accuracy(aggregate(records), figs / f"accuracy.{fmt}"))
    if data_dir is None:
        cands = [Path(r["data_dir"]) for r in records if r.get("data_dir")]
        data_dir = next((d for d in cands if (d / "manifest.json").is_file()), None)
    if data_dir is not None:
        data_dir = Path(data_dir)
        paths.update({f"{k}.{fmt}": v for k, v in render_scenes(data_dir, figs, fmt=fmt).items()})
        g = draw_fig1(records, data_dir, figs, fmt=fmt)
        if g:
            paths[f"fnlp_graph.{fmt}"] = g
    return paths
