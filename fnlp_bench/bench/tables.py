"""Tables I-III as Markdown and CSV (:func:`build_tables`), our numbers beside the paper's.

Tables I and II come from the leaderboard records (:func:`fnlp_bench.bench.leaderboard.aggregate`:
mean ± std over seeds, in percent; with a single seed the value is printed with ``n=1`` and no
std; Table I adds the 95 % bootstrap interval over the split's NLPs, ``94.8 ± 1.2 [92.9, 96.4]``),
Table III from a saved :func:`fnlp_bench.bench.table3.run_table3` result.  Each metric table is
written as ``.md``, ``.csv`` and ``.json`` (the aggregated rows).  The "Train" column is the
held-out ``test`` split where a dataset has one, else the ``train`` split, titled
:data:`~fnlp_bench.bench.leaderboard.TRAIN_FIT_TITLE` (:func:`~fnlp_bench.bench.leaderboard.table_splits`).  The paper's
values (:mod:`fnlp_bench.bench.paper`) stand beside ours in the Markdown (and in the CSV's
``paper`` column); they come from a different dataset, for orientation only.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Mapping, Sequence

from fnlp_bench.bench.leaderboard import (
    CI_LEVEL, MODEL_TITLES, TABLE_METRICS, TRAIN_FIT_TITLE, aggregate, load_records, model_order, split_order,
    split_title, table_splits,
)
from fnlp_bench.bench.paper import PAPER_TABLE1, PAPER_TABLE2, PAPER_TABLE3

__all__ = ["build_tables"]

_PAPER = {"table1": PAPER_TABLE1, "table2": PAPER_TABLE2}
_CAPTION = {
    "table1": "Table I: classification accuracy (%), (feasible variables, infeasible variables).",
    "table2": "Table II: predicted infeasible subgraphs by CCA at δ=0.5 (%), (found / total, minimal / found).",
    "table3": "Table III: finding one MIS, (solved NLPs, time) normalised by GNN+g1.",
}


def _fmt_ms(row: Mapping | None) -> str:
    """``mean ± std`` in percent; the bare value when there is one seed (the ``n`` column says ``n=1``);
    ``[low, high]`` after it where the row has a bootstrap interval."""
    if row is None or row["mean"] is None:
        return "–"
    text = f"{100 * row['mean']:.1f}"
    if row["n"] > 1 and row["std"] is not None:
        text += f" ± {100 * row['std']:.1f}"
    if row.get("ci"):
        text += f" [{100 * row['ci'][0]:.1f}, {100 * row['ci'][1]:.1f}]"
    return text


def _fmt_paper(v) -> str:
    return "–" if v is None else f"({v[0]:g}, {v[1]:g})"


def _markdown_table(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in body]
    return "\n".join(lines)


def _write_metric_table(rows: Sequence[Mapping], table: str, out_dir: Path) -> tuple[Path, Path, Path]:
    mine = [r for r in rows if r["table"] == table]
    m1, m2 = TABLE_METRICS[table]
    paper = _PAPER[table]
    csv_path, md_path, json_path = out_dir / f"{table}.csv", out_dir / f"{table}.md", out_dir / f"{table}.json"
    have = {sha: {r["split"] for r in mine if r["dataset_sha256"] == sha} for sha in {r["dataset_sha256"] for r in mine}}

    def paper_value(r):  # the paper's Train column is held-out data: our test split, or train where there is none
        col = "train" if r["split"] == "test" else r["split"]
        if r["split"] == "train" and "test" in have[r["dataset_sha256"]]:
            return None
        pv = paper.get(r["model"], {}).get(col)
        return None if pv is None else pv[TABLE_METRICS[table].index(r["metric"])] / 100.0

    with open(csv_path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["dataset", "dataset_sha256", "model", "split", "metric", "mean", "std", "ci_low", "ci_high", "n",
                    "seeds", "paper"])
        for r in mine:
            pval, ci = paper_value(r), r.get("ci") or ["", ""]
            w.writerow([r["dataset"], r["dataset_sha256"], r["model"], r["split"], r["metric"],
                        "" if r["mean"] is None else repr(r["mean"]), "" if r["std"] is None else repr(r["std"]),
                        *(repr(x) if x != "" else "" for x in ci),
                        r["n"], " ".join(map(str, r["seeds"])), "" if pval is None else repr(pval)])
    json_path.write_text(json.dumps({"table": table, "metrics": list(TABLE_METRICS[table]),
                                     "ci_level": CI_LEVEL if table == "table1" else None,
                                     "rows": [{**r, "paper": paper_value(r)} for r in mine]}, indent=2) + "\n")
    parts = [f"# {_CAPTION[table]}", "",
             "Ours: mean ± std over seeds (ddof=1; `n=1` = a single seed), in percent"
             + (f"; in brackets the {100 * CI_LEVEL:.0f} % bootstrap interval over the split's NLPs (2000 "
                "resamples of the NLPs, the seeds' accuracies averaged per resample)" if table == "table1" else "")
             + ". \"Train\" is the held-out `test` split (Train's distribution, never trained on or used for "
             f"choices); a dataset without one shows its `train` split as \"{TRAIN_FIT_TITLE}\" (the data the "
             "models were fitted on). Rule: the best one-sentence rule of `fnlp_bench.learn.rule`, chosen on "
             "validation. Paper: the published numbers on the authors' dataset, for orientation only.", ""]
    datasets = sorted({(r["dataset"], r["dataset_sha256"]) for r in mine})
    if not datasets:
        parts += ["_No leaderboard records yet._", ""]
    for name, sha in datasets:
        sub = [r for r in mine if r["dataset_sha256"] == sha]
        splits = table_splits(r["split"] for r in sub)
        idx = {(r["model"], r["split"], r["metric"]): r for r in sub}
        header = ["model", "source", "seeds"] + [split_title(s, splits) for s in splits]
        body = []
        for model in model_order(r["model"] for r in sub):
            title = MODEL_TITLES.get(model, model)
            n = max((r["n"] for r in sub if r["model"] == model), default=0)
            body.append([title, "ours" if model in MODEL_TITLES else "submitted", f"n={n}"]
                        + [f"({_fmt_ms(idx.get((model, s, m1)))}, {_fmt_ms(idx.get((model, s, m2)))})" for s in splits])
            if model in paper:
                body.append([title, "paper", ""] + [_fmt_paper(paper[model].get("train" if s == "test" else s))
                                                    for s in splits])
        parts += [f"## Dataset `{name}` (data checksum `{sha[:8]}`)", "", _markdown_table(header, body), ""]
    md_path.write_text("\n".join(parts))
    return md_path, csv_path, json_path


def _write_table3(t3: Mapping, out_dir: Path) -> tuple[Path, Path]:
    splits = split_order(t3["table3"])  # paper order, the pooled "all" last (JSON keys may be sorted)
    shown = set(splits)
    methods = list(t3.get("methods") or next(iter(t3["table3"].values())).keys())
    csv_path, md_path = out_dir / "table3.csv", out_dir / "table3.md"

    def f(x):
        return "–" if x is None else f"{x:.2f}"

    with open(csv_path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["split", "method", "solved_norm", "time_norm", "calls", "time_s", "n_nlps",
                    "n_stored_mis", "n_certified", "n_refuted", "paper_solved_norm", "paper_time_norm"])
        for s in splits:
            sm = t3.get("splits", {}).get(s, {})
            for m in methods:
                v = t3["table3"][s].get(m, [None, None])
                raw = sm.get("methods", {}).get(m, {})
                pv = PAPER_TABLE3.get(m, {}).get(s)
                w.writerow([s, m, "" if v[0] is None else repr(v[0]), "" if v[1] is None else repr(v[1]),
                            raw.get("calls", ""), raw.get("time_s", ""), sm.get("n", ""), raw.get("n_stored_mis", ""),
                            raw.get("n_certified", ""), raw.get("n_refuted", ""),
                            "" if pv is None else pv[0], "" if pv is None else pv[1]])
    header = ["method", "source"] + [split_title(s, shown) for s in splits]
    body = []
    for m in methods:
        body.append([m, "ours"] + [f"({f(t3['table3'][s].get(m, [None, None])[0])}, "
                                   f"{f(t3['table3'][s].get(m, [None, None])[1])})" for s in splits])
        if m in PAPER_TABLE3:
            body.append([m, "paper"] + [_fmt_paper(PAPER_TABLE3[m].get("train" if s == "test" else s)) for s in splits])
    ns = ", ".join(f"{split_title(s, shown)} {t3['splits'][s]['n']}" for s in splits if s in t3.get("splits", {}))
    text = [f"# {_CAPTION['table3']}", "",
            f"Ours: sums over the first infeasible NLPs of each split (NLPs: {ns}); solved NLPs = solver "
            "calls (cache hits excluded, relaxed solves of the expert included), time = wall time of the "
            "extraction without the GNN's inference; one run per NLP and method, each with a fresh cache. "
            f"GNN run `{t3.get('gnn_run_dir')}`, data `{t3.get('data_dir')}`, oracle seed {t3.get('seed')}."
            + (" Every method runs with the neighbour-witness guard (its conflict is re-solved from the witnesses of "
               "its first two one-smaller subgraphs, a refuted one is repaired; those solves and their time "
               "are counted)." if t3.get("guard") else ""),
            "", _markdown_table(header, body), ""]
    pooled = t3.get("splits", {}).get("all", {}).get("methods", {})
    if pooled and all("n_certified" in pooled.get(m, {}) for m in methods):
        n_all = t3["splits"]["all"].get("n", "")
        text += ["Conflicts returned that are certified MIS (checked after timing, fresh cache; refuted = "
                 "solves from a one-smaller subgraph's witness, i.e. a solver miss), over all "
                 f"{n_all} NLPs: " + ", ".join(f"{m} {pooled[m]['n_certified']}"
                                               f" ({pooled[m]['n_refuted']} refuted"
                                               + (f", {pooled[m]['n_repairs']} repaired" if "n_repairs" in pooled[m]
                                                  and t3.get("guard") else "") + ")" for m in methods) + ".", ""]
    md_path.write_text("\n".join(text))
    return md_path, csv_path


def build_tables(leaderboard_dir: Path | str, out_dir: Path | str | None = None) -> dict[str, str]:
    """Write ``table1.md/.csv/.json``, ``table2.md/.csv/.json`` (from ``runs/*.json``) and, if
    ``<leaderboard_dir>/table3.json`` exists, ``table3.md/.csv`` into ``out_dir`` (default
    ``leaderboard_dir``).  Returns ``{name: path}``."""
    lb = Path(leaderboard_dir)
    out = Path(out_dir) if out_dir is not None else lb
    out.mkdir(parents=True, exist_ok=True)
    rows = aggregate(load_records(lb))
    paths: dict[str, str] = {}
    for table in TABLE_METRICS:
        md, cs, js = _write_metric_table(rows, table, out)
        paths[f"{table}.md"], paths[f"{table}.csv"], paths[f"{table}.json"] = str(md), str(cs), str(js)
    t3p = lb / "table3.json"
    if t3p.is_file():
        md, cs = _write_table3(json.loads(t3p.read_text()), out)
        paths["table3.md"], paths["table3.csv"] = str(md), str(cs)
    return paths
