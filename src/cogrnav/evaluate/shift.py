"""``cogrnav study shift``: the learned agents on test rooms whose objects moved (no training).

The paper says the LLM prior lets the agent "reason beyond visual co-occurrence observed in
training environments". The test: bake the test rooms again under a placement shift (the
generator's ``--shift``, with the training dataset's ResNet-18 weights so that the features
mean the same), then score the study's trained checkpoints there, each as selected on val:

* GAL+TVD, the commonsense-free PR teacher;
* COGR+TVD+PR with the prior it was trained with (the training rooms' world);
* COGR+TVD+PR with the evaluated rooms' own co-occurrence swapped in (:meth:`Policy.set_prior`):
  the prior that "matches the test rooms". It reads the test rooms, so no agent can have it; it
  is the most any prior could tell, standing in for an LLM that knew the new placements.

on both worlds: the unshifted test rooms (the training dataset's test split) and the shifted
ones. The claims, in test SR points with the report's paired bootstrap (episodes paired within a
world; the student and its own teacher, and a checkpoint and itself, paired over seeds):

* matched prior > GAL+TVD, per world, and **how much more** under the shift than without it
  (the two worlds' bootstraps are independent, so their draws are subtracted);
* matched prior > training prior, per world (what the swap alone buys);
* training prior > GAL+TVD, per world.

Every scoring is kept in ``OUT/evals/`` with a fingerprint (checkpoint, dataset, episode list,
decoding, prior) and reused, so a killed run resumes. Writes ``OUT/shift.md`` and
``OUT/shift.json``.

    cogrnav study shift --runs runs/study/runs --shifted data/quick-inverted --out runs/study/shift
"""

from __future__ import annotations

import json
import logging
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

log = logging.getLogger(__name__)

TEACHER, STUDENT = "GAL+TVD", "COGR+TVD+PR"


@dataclass
class ShiftConfig:
    """Score the study's PR students and teachers on shifted test rooms (no training)."""

    runs: Path
    """The study's runs folder (``cogrnav study core --out OUT`` -> ``OUT/runs``)."""
    shifted: Path
    """Dataset whose test rooms were baked under a placement shift with the training dataset's
    ResNet-18 weights (``cogrnav bake ... --shift inverted --resnet-weights
    DATA/weights/resnet18.pt``)."""
    out: Path | None = None
    """Output folder; default: next to ``--runs`` (``OUT/shift``)."""
    data: Path | None = None
    """The unshifted dataset; default: the one the runs were trained on."""
    decode: Literal["greedy", "sample"] = "sample"
    """How actions are chosen (the study samples; docs/study.md, "The Done collapse")."""
    decode_seed: int = 0
    """Seed of the sampled actions."""
    episodes: int | None = None
    """Episodes per world (balanced over room types); None: the whole fixed test list."""
    device: str = "cpu"
    """Torch device of the policies."""
    threads: int | None = 1
    """torch threads (1 is fastest for these small models on a busy 2-core machine)."""
    progress: bool = True
    """Progress bars (stderr)."""
    quiet: bool = False
    """Print only the table, warnings and errors."""


def _weights_sha(data: Path) -> str | None:
    meta = json.loads((Path(data) / "dataset.json").read_text())
    sha = ((meta.get("stages") or {}).get("resnet18") or {}).get("weights_sha256")
    return str(sha) if sha else None


def _family(data: Path) -> str:
    return str(json.loads((Path(data) / "dataset.json").read_text()).get("family"))


def check_worlds(data: Path, shifted: Path) -> None:
    """Refuse a shifted dataset whose features would mean something else than the training
    dataset's (another family, or another ResNet-18), naming the fix."""
    from cogrnav.errors import DataError

    for p in (data, shifted):
        if not (Path(p) / "dataset.json").is_file():
            raise DataError(f"{p}: no dataset.json (bake it with `cogrnav bake`)")
    if _family(data) != _family(shifted):
        raise DataError(
            f"{shifted}: family {_family(shifted)!r}, but the runs were trained on "
            f"{_family(data)!r} ({data})"
        )
    a, b = _weights_sha(data), _weights_sha(shifted)
    if a is None or a != b:
        raise DataError(
            f"{shifted}: its ResNet-18 weights (sha256 {b}) are not the training dataset's "
            f"({a}), so the trained policies would read different features; re-bake it with "
            f"--resnet-weights {Path(data) / 'weights' / 'resnet18.pt'}"
        )


def test_rooms_prior(data: Path, out: Path, name: str) -> Path:
    """The evaluated (test) rooms' own visual co-occurrence, saved as ``out/{name}.json``: the
    prior that matches these rooms (it reads them: no agent may have it)."""
    from cogrnav.commonsense.prior import save_prior
    from cogrnav.commonsense.scenes import ScenesConfig, build_scenes_prior
    from cogrnav.fingerprint import dataset_id, read_inputs
    from cogrnav.offline.io import write_json_atomic
    from cogrnav.offline.reader import OfflineDataset

    path = out / f"{name}.json"
    side = out / f"{name}.inputs.json"
    want = {"data": dataset_id(data), "split": "test"}
    # Rebuilt only when the rooms change: the file's sha256 is part of every scoring's
    # fingerprint, and a rebuilt file (new provenance time) would re-score everything.
    if path.is_file() and read_inputs(side) == want:
        return path
    fam = OfflineDataset(data).family
    prior = build_scenes_prior(
        list(fam.targets),
        list(fam.categories),
        ScenesConfig(data=Path(data), split="test", allow_unseen=True),
        family=fam.name,
    )
    prior.provenance["label"] = "MATCHES THE TEST ROOMS (reads them): " + str(
        prior.provenance.get("label", "")
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    save_prior(prior, path)
    write_json_atomic(side, want, indent=1)
    return path


def _score(
    ckpt: Path, data: Path, prior: Path | None, out: Path, cfg: ShiftConfig
) -> list[dict[str, Any]]:
    """Records of ``ckpt`` on ``data``'s test list (with ``prior`` swapped in), reused while
    its fingerprint is unchanged."""
    from cogrnav.evaluate.metrics import read_records, write_records
    from cogrnav.evaluate.runner import evaluate
    from cogrnav.evaluate.select import fixed_episodes, inputs_path, scoring_inputs
    from cogrnav.fingerprint import file_sha256, read_inputs
    from cogrnav.offline.io import write_json_atomic
    from cogrnav.train.builder import resolve_device
    from cogrnav.train.policy import load_policy

    eps = fixed_episodes(data, "test", cfg.episodes)
    want = scoring_inputs(ckpt, data, "test", eps, None, None, cfg.decode, cfg.decode_seed)
    want["prior_sha256"] = file_sha256(prior) if prior is not None else None
    side = inputs_path(out)
    if out.is_file() and read_inputs(side) == want:
        return read_records(out)
    side.unlink(missing_ok=True)
    policy = load_policy(ckpt, resolve_device(cfg.device))
    policy.set_decode(cfg.decode, cfg.decode_seed)
    if prior is not None:
        from cogrnav.commonsense.prior import load_prior
        from cogrnav.offline.reader import OfflineDataset

        p = load_prior(prior)
        policy.set_prior(p.aligned(OfflineDataset(data).family), p.label)
    recs = evaluate(data, "test", policy, episodes=eps, progress=cfg.progress)
    write_records(out, recs)
    write_json_atomic(side, want, indent=1)
    return recs


def _table(recs: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """room -> {episode -> 100 * success} (the report's claim input)."""
    from cogrnav.evaluate.report import _episode_table

    tab = _episode_table(recs, "sr", "all") or {}
    return {room: {k: 100.0 * v for k, v in d.items()} for room, d in tab.items()}


def _interval(draws: Any) -> tuple[float, float] | None:
    import numpy as np

    if draws is None:
        return None
    d = np.asarray(draws, dtype=float)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return None
    lo, hi = np.percentile(d, [2.5, 97.5])
    return float(lo), float(hi)


def run_shift(cfg: ShiftConfig) -> dict[str, Any]:
    """Score, compare, write ``shift.md`` / ``shift.json``; returns the JSON record."""
    import numpy as np

    from cogrnav.errors import DataError
    from cogrnav.evaluate.metrics import summarize
    from cogrnav.evaluate.report import (
        ReportConfig,
        find_runs,
        load_run,
        paired_difference,
        primary_prior,
        shared_lineage,
        verdict,
    )
    from cogrnav.offline.io import write_json_atomic

    out = cfg.out or Path(cfg.runs).parent / "shift"
    rcfg = ReportConfig(runs=[cfg.runs], out=out, decode=cfg.decode, score_missing=False)
    results = [r for r in (load_run(p, rcfg) for p in find_runs([cfg.runs])) if r is not None]
    main = primary_prior(results)
    teachers = sorted((r for r in results if r.model == TEACHER), key=lambda r: r.seed)
    students = sorted(
        (r for r in results if r.model == STUDENT and r.prior == main), key=lambda r: r.seed
    )
    if not teachers or not students:
        raise DataError(
            f"{cfg.runs}: needs scored {TEACHER} and {STUDENT} runs (run `cogrnav study core` "
            f"first; found {len(teachers)} and {len(students)}, decoding {cfg.decode})"
        )
    data = Path(cfg.data or students[0].data)
    check_worlds(data, cfg.shifted)
    worlds = {"unshifted": data, "shifted": Path(cfg.shifted)}
    matched = {w: test_rooms_prior(d, out / "priors", f"test_rooms_{w}") for w, d in worlds.items()}
    if cfg.threads:
        import torch

        torch.set_num_threads(cfg.threads)

    rows: dict[str, dict[str, list[tuple[Any, list[dict[str, Any]]]]]] = {}
    for w, d in worlds.items():
        rows[w] = {TEACHER: [], f"{STUDENT}, training prior": [], f"{STUDENT}, matched prior": []}
        for r in teachers:
            ck = r.path / r.best_checkpoint
            f = out / "evals" / f"{w}__{r.path.parent.name}_{r.path.name}.jsonl"
            rows[w][TEACHER].append((r, _score(ck, d, None, f, cfg)))
        for r in students:
            ck = r.path / r.best_checkpoint
            stem = f"{w}__{r.path.parent.name}_{r.path.name}"
            rows[w][f"{STUDENT}, training prior"].append(
                (r, _score(ck, d, None, out / "evals" / f"{stem}.jsonl", cfg))
            )
            rows[w][f"{STUDENT}, matched prior"].append(
                (r, _score(ck, d, matched[w], out / "evals" / f"{stem}__matched.jsonl", cfg))
            )

    def cell(items: list[tuple[Any, list[dict[str, Any]]]]) -> dict[str, Any]:
        sums = [summarize(recs)["overall"]["all"] for _, recs in items]
        return {
            "sr": float(np.mean([s["sr"] for s in sums]) * 100),
            "spl": float(np.mean([s["spl"] for s in sums]) * 100),
            "seeds": [round(100 * s["sr"], 1) for s in sums],
        }

    def compare(a: str, b: str, w: str) -> dict[str, Any]:
        ra, rb = rows[w][a], rows[w][b]
        same = [x for x, _ in ra] == [x for x, _ in rb]
        pairs = [(i, i) for i in range(len(ra))] if same else shared_lineage(
            [x for x, _ in ra], [x for x, _ in rb]
        )  # fmt: skip
        d = paired_difference(
            [_table(recs) for _, recs in ra], [_table(recs) for _, recs in rb], seed_pairs=pairs
        )
        assert d is not None
        lo, hi = d.interval if d.interval is not None else (None, None)
        return {
            "claim": f"{a} > {b}", "world": w, "difference": d.mean, "lo": lo, "hi": hi,
            "seed_paired": d.seed_paired, "verdict": verdict(d.mean, lo, hi), "_draws": d.draws,
        }  # fmt: skip

    claims: list[dict[str, Any]] = []
    for a, b in (
        (f"{STUDENT}, matched prior", TEACHER),
        (f"{STUDENT}, matched prior", f"{STUDENT}, training prior"),
        (f"{STUDENT}, training prior", TEACHER),
    ):
        per = {w: compare(a, b, w) for w in worlds}
        claims += per.values()
        gap = per["shifted"]["difference"] - per["unshifted"]["difference"]
        da, db = per["shifted"]["_draws"], per["unshifted"]["_draws"]
        iv = (
            _interval(np.asarray(da) - np.asarray(db))
            if da is not None and db is not None
            else None
        )
        claims.append({
            "claim": f"{a} > {b}: shifted minus unshifted", "world": "shifted - unshifted",
            "difference": gap, "lo": iv[0] if iv else None, "hi": iv[1] if iv else None,
            "seed_paired": False,
            "verdict": verdict(gap, *(iv if iv else (None, None))),
        })  # fmt: skip
    for c in claims:
        c.pop("_draws", None)

    table = {w: {name: cell(items) for name, items in rs.items()} for w, rs in rows.items()}
    record = {
        "runs": str(cfg.runs), "data": str(data), "shifted": str(cfg.shifted),
        "decode": cfg.decode, "decode_seed": cfg.decode_seed,
        "episodes": {w: len(rows[w][TEACHER][0][1]) for w in worlds},
        "main_prior": main, "matched_priors": {w: str(p) for w, p in matched.items()},
        "table": table, "claims": claims,
    }  # fmt: skip
    write_json_atomic(out / "shift.json", record, indent=1)
    (out / "shift.md").write_text(_markdown(record))
    return record


def _markdown(rec: dict[str, Any]) -> str:
    shifted = json.loads((Path(rec["shifted"]) / "dataset.json").read_text()).get("shift")
    dec = "SAMPLED actions from pi(.|s)" if rec["decode"] == "sample" else "greedy (argmax)"
    lines = [
        f"### Commonsense shift: the trained agents on test rooms baked with shift `{shifted}`",
        "",
        f"Test SR / SPL (%), mean over seeds; seeds' SR in brackets. {rec['episodes']['unshifted']}"
        f" unshifted and {rec['episodes']['shifted']} shifted test episodes; evaluation: {dec}. "
        '"matched prior" = the evaluated rooms\' own co-occurrence swapped into the trained '
        "COGR model: it READS THE TEST ROOMS, a ceiling no agent can have. Main prior: "
        f"{rec['main_prior']}.",
        "",
        "| model | unshifted test rooms | shifted test rooms |",
        "|---|---|---|",
    ]
    for name in rec["table"]["unshifted"]:
        cells = []
        for w in ("unshifted", "shifted"):
            c = rec["table"][w][name]
            cells.append(f"{c['sr']:.1f} / {c['spl']:.1f} ({', '.join(map(str, c['seeds']))})")
        lines.append(f"| {name} | {' | '.join(cells)} |")
    lines += ["", "Claims (test SR points, 95 % paired bootstrap):", ""]
    for c in rec["claims"]:
        iv = "no interval" if c["lo"] is None else f"[{c['lo']:+.1f}, {c['hi']:+.1f}]"
        how = ", seeds paired" if c["seed_paired"] else ""
        lines.append(
            f"- {c['claim']} ({c['world']}): {c['difference']:+.1f} {iv}: **{c['verdict']}**{how}"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    import tyro

    from cogrnav.cli import apply_quiet

    cfg = tyro.cli(ShiftConfig, args=argv, prog="cogrnav study shift", description=__doc__)
    apply_quiet(cfg)
    rec = run_shift(cfg)
    out = cfg.out or Path(cfg.runs).parent / "shift"
    print((out / "shift.md").read_text())
    log.info(f"shift test: {out / 'shift.json'} ({len(rec['claims'])} claims)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
