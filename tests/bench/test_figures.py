"""The report's figures (fnlp_bench.bench.figures): inside the canvas, seeds and the target line on the accuracy
plot, labelled scene panels, PNG at 200 dpi or PDF / SVG (synthetic inputs only; the dataset-backed report is
tests/bench/test_table3.py)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from PIL import Image

from fnlp_bench.bench import (
    FIGURE_DPI, TARGET_ACCURACY, accuracy_figure, leaderboard_record, nlp_figure, plot_accuracy, report,
    scenes_figure, write_record,
)
from fnlp_bench.errors import UserError
from toy_nlp import toy_record, write_fake_dataset


def _drawn(fig):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


def _inside(fig, artist, renderer):
    bb, fb = artist.get_window_extent(renderer), fig.bbox
    return fb.x0 - 0.5 <= bb.x0 and bb.x1 <= fb.x1 + 0.5 and fb.y0 - 0.5 <= bb.y0 and bb.y1 <= fb.y1 + 0.5


def _titles(fig):
    out = [ax.title for ax in fig.axes if ax.get_title()]
    return out + ([fig._suptitle] if fig._suptitle is not None else [])


def _rows(seeds_by_model, splits=("train", "blocks", "val")):
    rows = []
    for model, seeds in seeds_by_model.items():
        for split in splits:
            for metric, v in (("acc_feasible", 0.95), ("acc_infeasible", 0.85)):
                rows.append({"dataset": "fake-v1", "dataset_sha256": "f" * 64, "model": model, "split": split,
                             "table": "table1", "metric": metric, "mean": v, "std": 0.01 if len(seeds) > 1 else None,
                             "n": len(seeds), "seeds": list(seeds), "values": [v] * len(seeds)})
    return rows


def test_accuracy_figure_says_the_seeds_and_draws_the_target():
    fig = accuracy_figure(_rows({"gnn": [0, 1, 2], "mlp": [0]}))
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "GNN (3 seeds)" in labels and "MLP (1 seed)" in labels and "90 % target" in labels
    assert "per model in the legend" in fig._suptitle.get_text() and "fake-v1" in fig._suptitle.get_text()
    assert len(fig.axes) == 2
    for ax in fig.axes:
        lines = [ln for ln in ax.get_lines() if ln.get_label() == "90 % target"]
        assert len(lines) == 1 and set(lines[0].get_ydata()) == {TARGET_ACCURACY} == {90.0}
        assert ax.get_ylim()[1] > TARGET_ACCURACY
        # no val; no held-out test split: train is the fit data, and says so
        assert [t.get_text() for t in ax.get_xticklabels()] == ["Train (fit data)", "+Blocks"]
    r = _drawn(fig)
    for artist in _titles(fig) + [fig.legends[0]]:
        assert _inside(fig, artist, r), artist
    same = accuracy_figure(_rows({"gnn": [0, 1], "mlp": [3, 4]}))
    assert same._suptitle.get_text().endswith("mean ± std over 2 seeds")
    held_out = accuracy_figure(_rows({"gnn": [0, 1]}, splits=("train", "val", "test", "blocks")))
    for ax in held_out.axes:  # the held-out test split is the Train column; train (fit data) is not shown
        assert [t.get_text() for t in ax.get_xticklabels()] == ["Train", "+Blocks"]


def test_nlp_figure_title_and_legend_inside():
    fig = nlp_figure(toy_record(["handover r0 r1 b0"] * 12, "toy-000001"), np.array([0.9, 0.8, 0.1, 0.2, 0.7, 0.3]))
    r = _drawn(fig)
    assert "\n" in fig._suptitle.get_text()  # a long action list is wrapped, not cut
    for artist in _titles(fig) + [fig.axes[0].get_legend()]:
        assert _inside(fig, artist, r), artist


def test_scenes_figure_titles_inside_and_labels_at_the_pixels():
    rng = np.random.default_rng(0)
    panels = {s: (rng.integers(0, 255, (600, 800, 3), dtype=np.uint8), [("r0", 100.0, 200.0), ("b1", 640.5, 77.25)])
              for s in ("train", "blocks", "robots")}
    fig = scenes_figure(panels)
    r = _drawn(fig)
    assert [ax.get_title() for ax in fig.axes] == ["Train", "+Blocks", "+Robots"]
    for t in _titles(fig):
        assert _inside(fig, t, r), t.get_text()
    for ax in fig.axes:
        texts = {t.get_text(): t.get_position() for t in ax.texts}
        assert texts == {"r0": (99.5, 199.5), "b1": (640.0, 76.75)}  # pixel u at data u - 0.5 (imshow)


def test_titles_were_cut_off_with_tight_layout():
    """The check above can fail: the old layout (tight_layout around equal-aspect images) put the
    panel titles above the canvas."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 3.2))
    for k, ax in enumerate(fig.subplots(1, 3)):
        ax.imshow(np.zeros((360, 480, 3), dtype=np.uint8))
        ax.set_title(f"panel {k}")
        ax.axis("off")
    fig.tight_layout()
    r = _drawn(fig)
    assert not all(_inside(fig, ax.title, r) for ax in fig.axes)


def test_png_figures_are_200_dpi_and_vector_formats_work(tmp_path):
    rows = _rows({"gnn": [0, 1]})
    p = plot_accuracy(rows, tmp_path / "acc.png")
    assert FIGURE_DPI >= 200 and Image.open(p).info["dpi"] == pytest.approx((FIGURE_DPI, FIGURE_DPI), abs=0.1)
    assert Image.open(p).size == (10 * FIGURE_DPI, int(4.4 * FIGURE_DPI))
    for fmt, magic in (("pdf", b"%PDF-"), ("svg", b"<?xml")):
        a = plot_accuracy(rows, tmp_path / f"a.{fmt}").read_bytes()
        assert a[:5] == magic and a == plot_accuracy(rows, tmp_path / f"b.{fmt}").read_bytes()  # no time stamp
    assert "90 % target" in (tmp_path / "a.svg").read_text()  # text stays text


def _board(tmp_path):
    data = write_fake_dataset(tmp_path / "data", {"train": 4})
    lb = tmp_path / "lb"
    for seed in (0, 1):
        run = tmp_path / f"gnn{seed}"
        run.mkdir()
        (run / "config.json").write_text(json.dumps({"model": "gnn", "seed": seed}))
        (run / "metrics.json").write_text(json.dumps({"params": 10, "train_time_s": 1.0, "model": "gnn"}))
        ev = {"train": {"n_nlps": 4, "split": "train",
                        "table1": {"acc_feasible": 0.9 + seed / 100, "acc_infeasible": 0.8, "n_feasible": 10},
                        "table2": {"found_over_total": 0.5, "minimal_over_found": 0.5, "n_true_mis": 3}}}
        write_record(leaderboard_record(run, data, ev), lb)
    shutil.rmtree(data)  # the records' data_dir is gone: report draws no scene renders (fake scenes cannot be)
    return lb


def test_report_format_changes_only_the_figures(tmp_path):
    lb = _board(tmp_path)
    png = report(lb)
    tables = {k: open(v, "rb").read() for k, v in png.items() if k.startswith("table")}
    pdf = report(lb, fmt="pdf")
    svg = report(lb, fmt="svg")
    assert set(png) - set(tables) == {"accuracy.png"}
    assert set(pdf) - set(tables) == {"accuracy.pdf"} and set(svg) - set(tables) == {"accuracy.svg"}
    assert open(pdf["accuracy.pdf"], "rb").read(5) == b"%PDF-"
    assert open(svg["accuracy.svg"], "rb").read(5) == b"<?xml"
    assert {k: open(v, "rb").read() for k, v in svg.items() if k.startswith("table")} == tables
    with pytest.raises(UserError, match="unknown image format 'eps'"):
        report(lb, fmt="eps")
    assert not (lb / "figures" / "accuracy.eps").exists()
