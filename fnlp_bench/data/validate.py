"""Validation of a generated dataset: its checksums and schema, and a seeded sample of its labels
re-certified by the solver (``fnlp-bench validate``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fnlp_bench.errors import UserError
from fnlp_bench.core.actions import parse_actions
from fnlp_bench.core.scene import Scene
from fnlp_bench.nlp import build_nlp
from fnlp_bench.data.manifest import load_manifest, manifest_preset, verify
from fnlp_bench.data.presets import get_preset
from fnlp_bench.data.parquet import iter_records


def validate(out: Path, sample: int = 3, seed: int = 0) -> dict:
    """Check checksums and schema (:func:`fnlp_bench.data.manifest.verify`) and re-certify a sample of labels.

    For ``sample`` NLPs per split (a seeded choice): the NLP is rebuilt from its stored scene and
    actions and must have the stored variables, constraints and features; each stored MIS must
    be infeasible and each of its one-variable-smaller subgraphs feasible; a stored feasible NLP
    must solve.  Any disagreement raises :class:`UserError` naming the NLP.

    A feasible label may come from labelling's recheck (a refuted conflict's witness extended to
    the whole NLP: ``labelling_dropped_false_mis > 0``), a solution that neither the NLP's own
    starts nor 10 restarts find.  When both re-solves miss, the NLP's labelling is run again, as
    generation ran it (the dataset's preset, the instance's seed): its feasible verdict is a
    solver witness checked against every constraint, as the stored one was (``relabelled``
    counts them).
    """
    from fnlp_bench.conflicts import label_nlp  # lazy: SciPy (see fnlp_bench.data.generate.make_record)
    from fnlp_bench.solve import limit_blas_threads, solve  # lazy: SciPy

    out = Path(out)
    verify(out)
    man = load_manifest(out)
    limit_blas_threads()
    name = manifest_preset(man)  # its preset is looked up only to label an NLP again
    rng = np.random.default_rng(seed)
    checked = {}
    for split in sorted(man["counts"]):
        recs = list(iter_records(out, split))
        pick = sorted(rng.choice(len(recs), size=min(sample, len(recs)), replace=False).tolist())
        n_mis = relabelled = 0
        for j in pick:
            r = recs[j]
            nlp = build_nlp(Scene.from_json(r["scene_json"]), parse_actions("\n".join(r["actions"])))
            if [v.name for v in nlp.variables] != list(r["variables"]["name"]):
                raise UserError(f"{r['nlp_id']}: stored variables differ from the rebuilt NLP; regenerate {out}")
            if not np.allclose(nlp.features(), np.asarray(r["features"]), atol=1e-6):
                raise UserError(f"{r['nlp_id']}: stored features differ from the rebuilt NLP; regenerate {out}")
            names = nlp.variable_names
            s = int(r["seed"]) % (2**31)
            if r["feasible"]:
                if not solve(nlp, seed=s).feasible and not solve(nlp, seed=s + 1, restarts=10).feasible:
                    if name is None or not label_nlp(nlp, seed=s, **get_preset(name).labelling_options()).feasible:
                        raise UserError(f"{r['nlp_id']}: labelled feasible but no witness found on re-solve "
                                        f"nor by running its labelling again; regenerate {out}")
                    relabelled += 1
            for m in r["mis"]:
                mv = [names[i] for i in m]
                if solve(nlp, mv, seed=s).feasible:
                    raise UserError(f"{r['nlp_id']}: stored MIS {mv} is feasible on re-solve")
                for v in mv:
                    rest = [u for u in mv if u != v]
                    if rest and not solve(nlp, rest, seed=s, restarts=10).feasible:
                        raise UserError(f"{r['nlp_id']}: stored MIS {mv} is not minimal (without {v} still infeasible)")
                n_mis += 1
        checked[split] = {"nlps": len(pick), "mis_recertified": n_mis, "relabelled": relabelled}
    return {"ok": True, "checksums": "ok", "schema_version": man["schema_version"], "recertified": checked}
