"""``cogrnav commonsense``: build, show and compare the co-occurrence prior M (Eq. 1, Fig. 4).

cogrnav commonsense [build] --source {llm,embedding,scenes,uniform} --family {ithor,robothor}
                    --out FILE [--cache FILE] [--llm-base-url URL --llm-model NAME ...]
cogrnav commonsense [build] --source shuffled --base FILE [--shuffle-seed N] --out FILE
cogrnav commonsense show FILE [--out PNG]
cogrnav commonsense compare A B

Passing an LLM option (--llm-base-url, --llm-model) without --source builds the LLM prior
(--source llm is implied); with another explicit --source it is an error, never ignored.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import tyro

from cogrnav.categories import FAMILIES
from cogrnav.commonsense.prior import (
    Prior,
    PriorError,
    load_prior,
    save_prior,
    shuffled_prior,
    uniform_prior,
)

log = logging.getLogger(__name__)


@dataclass
class BuildCfg:
    """Build the prior file M (targets x categories) from one source."""

    out: Path
    """Prior file to write (JSON, format cogrnav-prior/1)."""
    source: Literal["llm", "embedding", "scenes", "uniform", "shuffled"] = "embedding"
    """llm = an OpenAI-compatible endpoint (the paper's method); embedding = offline WEAK STAND-IN
    (all-MiniLM-L6-v2 similarity, not an LLM); scenes = visual co-occurrence of the training
    scenes (--data); uniform = all zeros (ablation); shuffled = the rows of the prior file --base
    permuted across targets (ablation beyond the paper: same values, wrong relations). Left unset
    with --llm-base-url or --llm-model given, it is llm; another explicit source with LLM options
    is an error."""
    family: Literal["ithor", "robothor"] = "ithor"
    """Which targets and categories: ithor = 22 x 22, robothor = 12 targets x 22 categories.
    Not used by --source shuffled, which keeps the targets and categories of --base."""
    base: Path | None = None
    """Prior file whose rows --source shuffled permutes (needed there, unused otherwise)."""
    shuffle_seed: int = 0
    """Seed of the row derangement for --source shuffled (numpy default_rng)."""
    cache: Path | None = None
    """LLM query cache (JSON lines; resumable). Default: OUT with suffix .cache.jsonl."""
    llm_base_url: str | None = None
    """OpenAI-compatible endpoint, e.g. https://api.openai.com/v1, http://localhost:8000/v1 (vLLM),
    http://localhost:11434/v1 (Ollama), http://localhost:8080/v1 (llama.cpp server)."""
    llm_model: str | None = None
    """Model name, e.g. gpt-4o-mini-2024-07-18 (the paper's)."""
    llm_api_key_env: str = "OPENAI_API_KEY"
    """Name of the environment variable that holds the API key (not the key itself)."""
    temperature: float = 0.0
    """LLM sampling temperature."""
    samples: int = 1
    """LLM answers per prompt, averaged."""
    max_retries: int = 4
    """Retries per LLM query (bad answer, HTTP 429/5xx, timeout) before giving up."""
    timeout: float = 60.0
    """Seconds per LLM request."""
    max_tokens: int = 1024
    """LLM answer token limit."""
    structured: Literal["auto", "on", "off"] = "auto"
    """JSON-schema structured output: auto = ask, fall back to plain text if rejected."""
    seed: int | None = None
    """Sampling seed sent to the LLM server (seed + sample index), if it supports one."""
    backoff_base: float = 1.0
    """Seconds of the first retry wait (doubles per retry, with jitter)."""
    embedding_model: Path | None = None
    """Local sentence-transformers folder for --source embedding (default: the bundled MiniLM)."""
    data: Path | None = None
    """Offline dataset root for --source scenes (its train split is measured)."""
    scenes_level: Literal["view", "room"] = "view"
    """Co-occurrence unit for --source scenes: same view or same room."""
    scenes_visibility: Literal["auto", "gt_boxes", "visible_map"] = "auto"
    """Which per-view visibility file --source scenes reads."""
    scenes_min_pixels: int | None = None
    """Pixels for 'seen' in gt_boxes (default: dataset.json visibility_min_pixels)."""
    scenes_alpha: float = 1.0
    """Shrinkage pseudo-count towards chance for --source scenes."""
    scenes_allow_unseen: bool = False
    """Leave never-seen targets/categories at 0 (listed in provenance) instead of failing."""
    heatmap: Path | None = None
    """Also write the Fig. 4 heatmap PNG here."""
    progress: bool = True
    """Show the LLM query progress bar (stderr); ``--no-progress`` hides it."""
    quiet: bool = False
    """Print only warnings and errors: no status lines, no progress bar."""


@dataclass
class ShowCfg:
    """Write the Fig. 4 heatmap (targets x categories) of a prior file as PNG."""

    file: tyro.conf.Positional[Path]
    """Prior file."""
    out: Path | None = None
    """PNG to write (default: FILE with suffix .png)."""


@dataclass
class CompareCfg:
    """Agreement between two priors: Spearman rank correlation per target and overall."""

    a: tyro.conf.Positional[Path]
    """First prior file."""
    b: tyro.conf.Positional[Path]
    """Second prior file."""
    include_self: bool = False
    """Also compare each target's own column (every source rates it high)."""
    json_out: Path | None = None
    """Also write the numbers as JSON here."""


def _build(cfg: BuildCfg) -> int:
    fam = FAMILIES[cfg.family]
    targets, cats = list(fam.targets), list(fam.categories)
    t0 = time.perf_counter()
    prior: Prior
    if cfg.base is not None and cfg.source != "shuffled":
        raise PriorError(f"--base only applies to --source shuffled, not --source {cfg.source}")
    if cfg.source == "shuffled":
        if cfg.base is None:
            raise PriorError(
                "--source shuffled needs --base FILE (the prior file whose rows it permutes), "
                "e.g. --base prior_ithor.json"
            )
        prior = shuffled_prior(load_prior(cfg.base), cfg.shuffle_seed)
        targets, cats = prior.targets, prior.categories
        prior.provenance["base_file"] = str(cfg.base)
        if prior.provenance["rows_changed"] == 0:
            log.warning(
                f"note: every row of {cfg.base} equals the row it was swapped with (an all-zero "
                "prior?), so the shuffled prior is the same matrix as its base"
            )
    elif cfg.source == "uniform":
        prior = uniform_prior(targets, cats)
    elif cfg.source == "embedding":
        from cogrnav.commonsense.embedding import EmbeddingConfig, build_embedding_prior

        prior = build_embedding_prior(
            targets, cats, EmbeddingConfig(model_path=cfg.embedding_model)
        )
    elif cfg.source == "scenes":
        from cogrnav.commonsense.scenes import ScenesConfig, build_scenes_prior

        if cfg.data is None:
            raise PriorError("--source scenes needs --data ROOT (an offline dataset)")
        scfg = ScenesConfig(
            data=cfg.data,
            level=cfg.scenes_level,
            visibility=cfg.scenes_visibility,
            min_pixels=cfg.scenes_min_pixels,
            alpha=cfg.scenes_alpha,
            allow_unseen=cfg.scenes_allow_unseen,
        )
        prior = build_scenes_prior(targets, cats, scfg, family=cfg.family)
    else:
        from cogrnav.commonsense.llm import LLMConfig, build_llm_prior

        if not cfg.llm_base_url or not cfg.llm_model:
            raise PriorError(
                "--source llm needs --llm-base-url URL and --llm-model NAME, e.g. "
                "--llm-base-url https://api.openai.com/v1 --llm-model gpt-4o-mini-2024-07-18 "
                "(key in $OPENAI_API_KEY)"
            )
        lcfg = LLMConfig(
            base_url=cfg.llm_base_url,
            model=cfg.llm_model,
            api_key_env=cfg.llm_api_key_env,
            temperature=cfg.temperature,
            samples=cfg.samples,
            max_retries=cfg.max_retries,
            timeout=cfg.timeout,
            max_tokens=cfg.max_tokens,
            backoff_base=cfg.backoff_base,
            structured=cfg.structured,
            seed=cfg.seed,
        )
        cache = cfg.cache or cfg.out.with_suffix(".cache.jsonl")
        prior = build_llm_prior(
            lcfg, targets, cats, str(cache), progress=cfg.progress and not cfg.quiet
        )
    if cfg.source != "shuffled":  # a shuffled prior has its base's family, if recorded
        prior.provenance.setdefault("family", cfg.family)
    prior.provenance["build_seconds"] = round(time.perf_counter() - t0, 2)
    save_prior(prior, cfg.out)
    log.info(f"wrote {cfg.out}: {len(targets)} targets x {len(cats)} categories; {prior.label}")
    if prior.provenance.get("stand_in"):
        log.warning(
            "note: this prior is a WEAK STAND-IN computed without an LLM; for the paper's prior "
            "use --source llm (see docs/commonsense.md)"
        )
    if cfg.heatmap is not None:
        from cogrnav.commonsense.heatmap import render_heatmap

        log.info(f"wrote {render_heatmap(prior, cfg.heatmap)}")
    return 0


def _show(cfg: ShowCfg) -> int:
    from cogrnav.commonsense.heatmap import render_heatmap

    prior = load_prior(cfg.file)
    out = render_heatmap(prior, cfg.out or cfg.file.with_suffix(".png"))
    print(f"wrote {out}  ({prior.label})")
    return 0


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:+.3f}"


def _compare(cfg: CompareCfg) -> int:
    from rich.console import Console
    from rich.table import Table

    from cogrnav.categories import natural_name
    from cogrnav.commonsense.compare import compare_priors

    a, b = load_prior(cfg.a), load_prior(cfg.b)
    ag = compare_priors(a, b, include_self=cfg.include_self)
    con = Console()
    con.print(f"A: {cfg.a}  ({a.label})")
    con.print(f"B: {cfg.b}  ({b.label})")
    for k, v in ag.dropped.items():
        con.print(f"[yellow]not compared ({k.replace('_', ' ')}): {v}[/yellow]")
    tab = Table(title="rank agreement of m_p", caption="Spearman rho, A vs B")
    tab.add_column("target")
    tab.add_column("rho", justify="right")
    for t, r in ag.per_target.items():
        tab.add_row(natural_name(t), _fmt(r))
    con.print(tab)
    con.print(
        f"mean per-target rho {_fmt(ag.mean_rho)}; overall rho (all cells) {_fmt(ag.overall_rho)}; "
        f"mean |A-B| {ag.mean_abs_diff:.3f}; same top category for "
        + ("n/a" if ag.top1_agree is None else f"{ag.top1_agree:.0%}")
        + " of targets"
        + ("" if cfg.include_self else " (own column excluded)")
    )
    if cfg.json_out is not None:
        from cogrnav.offline.io import write_json_atomic

        write_json_atomic(
            cfg.json_out,
            {
                "a": str(cfg.a),
                "b": str(cfg.b),
                "per_target": ag.per_target,
                "mean_rho": ag.mean_rho,
                "overall_rho": ag.overall_rho,
                "mean_abs_diff": ag.mean_abs_diff,
                "top1_agree": ag.top1_agree,
                "dropped": ag.dropped,
                "include_self": cfg.include_self,
            },
            indent=1,
        )
    return 0


_SUB: dict[str, Callable[..., Any]] = {"build": BuildCfg, "show": ShowCfg, "compare": CompareCfg}
LLM_FLAGS = ("--llm-base-url", "--llm-model")


def _given(argv: list[str], flag: str) -> bool:
    return any(a == flag or a.startswith(flag + "=") for a in argv)


def resolve_source(cfg: BuildCfg, argv: list[str]) -> BuildCfg:
    """Never silently ignore LLM options: they imply ``--source llm`` when no source was given,
    and conflict with any other explicit ``--source`` (:class:`~cogrnav.errors.UsageError`)."""
    import dataclasses

    from cogrnav.errors import UsageError

    llm = [f for f in LLM_FLAGS if _given(argv, f)]
    if not llm or cfg.source == "llm":
        return cfg
    if _given(argv, "--source"):
        raise UsageError(
            f"{' and '.join(llm)} only apply to --source llm, but --source {cfg.source} was given; "
            f"pass --source llm to build the LLM prior, or drop {' '.join(llm)}"
        )
    log.info(
        f"cogrnav commonsense: {' and '.join(llm)} given: building the LLM prior (--source llm)"
    )
    return dataclasses.replace(cfg, source="llm")


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``cogrnav commonsense``; ``build`` is the default subcommand."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or (argv[0] not in _SUB and argv[0] not in ("-h", "--help")):
        argv = ["build", *argv]
    cfg = tyro.extras.subcommand_cli_from_dict(
        _SUB, args=argv, prog="cogrnav commonsense", description=__doc__
    )
    from cogrnav.commonsense.llm import LLMQueryError
    from cogrnav.commonsense.scenes import ScenesPriorError
    from cogrnav.errors import EXIT_USAGE, UsageError

    try:
        if isinstance(cfg, BuildCfg):
            from cogrnav.cli import apply_quiet

            apply_quiet(cfg)
            try:
                cfg = resolve_source(cfg, argv)
            except UsageError as e:
                print(f"cogrnav commonsense: error: {e}", file=sys.stderr)
                return EXIT_USAGE
            return _build(cfg)
        if isinstance(cfg, ShowCfg):
            return _show(cfg)
        return _compare(cfg)
    except (PriorError, LLMQueryError, ScenesPriorError, RuntimeError) as e:
        print(f"cogrnav commonsense: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
