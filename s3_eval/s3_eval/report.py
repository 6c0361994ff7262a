"""The evaluation report of ``./s3 eval``: the S3 paper's tables and figures on a run's
per-sample table, as Markdown with PNG figures beside the raw table (``samples.csv``).

Rates are over prompts (one executed clip per prompt and arm) with Wilson 95 % intervals;
excluded prompts (captions that ask for leaving the upright state) are counted and left out of
every rate; a real-motion control (rows of source ``real``) gets the same tables beside the
generated motion. ``report.md`` says where each number comes from.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from s3.selection import SEMANTIC_E_TOLERANCE, RiskNormalizer
from s3_eval import figures
from s3_eval.agreement import confusion
from s3_eval.arms import (ARM_TITLES, ARMS, UNION, ArmSummary, Prompt, PromptChoice, Rate,
                          choose, fitted_normalizer, group_prompts, pool_names, rate,
                          retargeter_order, summarize)
from s3_eval.curves import best_of_n_curve
from s3_eval.fall_prediction import fall_aurocs
from s3_eval.executed import projection_available
from s3_eval.semantic import (SemanticDistances, load_cache, load_g1, semantic_distances,
                             stage_scores_markdown)
from s3_eval.table import SOURCES, SampleRow, write_csv

REPORT_NAME = "report.md"
SAMPLES_NAME = "samples.csv"
CURVE_FIGURE = "best_of_n.png"
CATEGORY_FIGURE = "upright_by_category.png"


@dataclass
class SourceEvaluation:
    """Everything the report shows for one source (generated or real)."""

    source: str
    prompts: list[Prompt]
    excluded: list[Prompt]
    choices: dict[str, list[PromptChoice]]  # pool -> one per included prompt
    rows: list[SampleRow]                   # the included prompts' rows
    num_samples: int
    normalizer: RiskNormalizer = field(default_factory=RiskNormalizer)
    semantic: bool = False
    summaries: dict[str, dict[str, ArmSummary]] = field(default_factory=dict)


def _fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def _section(title: str, intro: str = "") -> list[str]:
    """A section's heading and its introductory paragraph."""
    return [f"## {title}", ""] + ([intro, ""] if intro else [])


def _table(header: Sequence[str], lines: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in line) + " |" for line in lines]
    return out + [""]


def _arms_of(ev: SourceEvaluation) -> tuple[str, ...]:
    return tuple(a for a in ARMS if a != "semantic" or ev.semantic)


def evaluate_source(source: str, prompts: Sequence[Prompt], retargeters: Sequence[str],
                    semantic: SemanticDistances) -> SourceEvaluation:
    """The arms of every pool over ``prompts`` of one source (excluded ones set aside)."""
    included = [p for p in prompts if not p.excluded]
    rows = [r for p in included for r in p.rows]
    normalizer = fitted_normalizer(rows)
    distances = semantic.distances if semantic.available else None
    ev = SourceEvaluation(
        source=source, prompts=included, excluded=[p for p in prompts if p.excluded],
        choices={pool: [choose(p, pool, retargeters, normalizer, distances) for p in included]
                 for pool in pool_names(retargeters)},
        rows=rows, num_samples=max((r.sample for r in rows), default=-1) + 1,
        normalizer=normalizer, semantic=distances is not None)
    ev.summaries = {pool: {arm: summarize(cs, arm) for arm in _arms_of(ev)}
                    for pool, cs in ev.choices.items()}
    return ev


def write_report(rows: list[SampleRow], out_dir: Path, cache_dir: Path | None = None, *,
                 semantic: SemanticDistances | None = None,
                 evaluator_files: Path | None = None) -> Path:
    """Write ``report.md``, its figures and ``samples.csv`` (and ``samples.parquet`` when
    pyarrow is installed) to ``out_dir``; the path of ``report.md``.

    ``cache_dir`` holds the run's per-sample cache, from which the semantic arm's distances
    (:func:`s3_eval.semantic.semantic_distances`) and the evaluator's stage scores are
    computed, with the evaluator files ``evaluator_files`` (default ``$S3_T2M_EVALUATOR``);
    ``semantic`` gives the distances directly instead. ValueError for an empty table.
    """
    if not rows:
        raise ValueError("the sample table is empty: nothing to report")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out_dir / SAMPLES_NAME)
    parquet = _write_parquet(rows, out_dir / "samples.parquet")
    samples, why_no_samples = load_cache(cache_dir)
    g1 = load_g1() if samples and not projection_available() else None
    if semantic is None:
        semantic = semantic_distances(rows, samples, why_no_samples, evaluator_files, g1)
    retargeters = retargeter_order(rows)
    prompts = group_prompts(rows)
    sources = [s for s in SOURCES if any(p.source == s for p in prompts)]
    sources += sorted({p.source for p in prompts} - set(sources))
    evals = [evaluate_source(s, [p for p in prompts if p.source == s], retargeters, semantic)
             for s in sources]
    lines = _header(evals, retargeters, semantic, parquet)
    lines += _arms_section(evals)
    lines += _agreement_section(evals)
    lines += _curve_section(evals, retargeters, out_dir)
    lines += _category_section(evals, out_dir)
    lines += _auroc_section(evals)
    lines += _union_section(evals, retargeters)
    lines += _low_pelvis_section(evals)
    lines += _semantic_section(evals, semantic)
    lines += _section("Semantic fidelity (HumanML3D text-motion evaluator)",
                      "One clip per prompt (the physics choice of the pool "
                      "shown in the figures unless named otherwise), R-precision and matching "
                      "score against its caption.")
    for ev in evals:
        lines += [f"**{ev.source}**", "",
                  stage_scores_markdown(ev.choices[primary_pool(ev)], samples, why_no_samples,
                                        evaluator_files, g1)]
    lines += _excluded_section(evals)
    path = out_dir / REPORT_NAME
    path.write_text("\n".join(lines) + "\n")
    return path


def _write_parquet(rows: Sequence[SampleRow], path: Path) -> bool:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False
    from s3_eval.table import FIELD_NAMES
    pq.write_table(pa.table({n: [getattr(r, n) for r in rows] for n in FIELD_NAMES}), path)
    return True


def primary_pool(ev: SourceEvaluation) -> str:
    """The pool the figures and splits show: S3's union when there are several retargeters."""
    return UNION if UNION in ev.choices else next(iter(ev.choices))


# -- sections ---------------------------------------------------------------------------------

def _header(evals, retargeters, semantic: SemanticDistances, parquet: bool) -> list[str]:
    lines = ["# S3 evaluation report", ""]
    policies = sorted({r.policy for ev in evals for r in ev.rows} - {""})
    for ev in evals:
        failed = sum(1 for r in ev.rows if r.error)
        lines.append(f"- **{ev.source}**: {_count(len(ev.prompts), 'prompt')} in the rates, "
                     f"{len(ev.excluded)} excluded (asked to leave the upright state), "
                     f"N = {_count(ev.num_samples, 'sample')} each, "
                     f"{_count(len(ev.rows), 'rollout')} ({failed} failed before a verdict: "
                     "counted REJECT, not upright)")
    lines += [f"- retargeters: {', '.join(retargeters)} (single sample: sample 0 under the "
              f"pool's first); policy: {', '.join(policies) or '-'}",
              f"- the raw table: `{SAMPLES_NAME}`" + (" and `samples.parquet`" if parquet else
                                                     " (Parquet: pyarrow is not installed)"),
              f"- semantic scores: {semantic.description}", "",
              "Rates are over prompts, with Wilson 95 % intervals in brackets. A pool is one "
              "prompt's samples under one retargeter (the paper's setting) or under all "
              f"retargeters together (`{UNION}`, what S3's selector ranks). The kinematic arm's "
              "risk features are z-scored over every sample of the evaluated source. Under the "
              "paper criterion a gate REJECT is exactly a fall, so the physics choice is "
              "upright exactly when the oracle is; selection shows in its PASS count and e.", ""]
    return lines


def _arm_line(ev: SourceEvaluation, pool: str, summary: ArmSummary) -> list[str]:
    g = summary.gates
    return [ev.source, pool, ARM_TITLES[summary.arm], summary.upright.text(),
            summary.tracked.text(), summary.tracked_strict.text(),
            *(("-",) * 4 if g is None else tuple(str(x) for x in g)), _fmt(summary.mean_e)]


def _arms_section(evals) -> list[str]:
    lines = _section("Arms",
                     "Upright: the executed clip did not fall; tracked: it also followed the "
                     "reference within the paper's tracking bounds (the oracle: any sample "
                     "was); strict: it also kept the base within the strict criterion's "
                     "position and heading bounds. PASS / CAUTION / REJECT: the paper's "
                     "hardware gate of the executed clip; none: the arm executes nothing "
                     "(every sample REJECT under its criterion). e: rad, mean joint tracking "
                     "error of the executed clips.")
    body = [_arm_line(ev, pool, s) for ev in evals for pool, arms in ev.summaries.items()
            for s in arms.values()]
    return lines + _table(("source", "pool", "arm", "upright", "tracked", "strict", "PASS",
                           "CAUTION", "REJECT", "none", "e [rad]"), body)


def _agreement_section(evals) -> list[str]:
    lines = _section("Tracked beside upright",
                     "Per rollout, the two criteria of the paper. Tracked implies upright, so the "
                     "disagreements are rollouts that stood without following the reference.")
    body = []
    for ev in evals:
        c = confusion(ev.rows)
        body.append([ev.source, str(c.total), str(c.upright_tracked), str(c.upright_not_tracked),
                     str(c.fallen_tracked), str(c.fallen_not_tracked), _fmt(c.agreement)])
    return lines + _table(("source", "rollouts", "upright & tracked", "upright, not tracked",
                           "fallen & tracked", "fallen, not tracked", "agreement"), body)


def _curve_section(evals, retargeters, out_dir: Path) -> list[str]:
    lines = _section("Best-of-N",
                     "The first n samples of each prompt, n = 1 .. N; the ceiling is the oracle at "
                     "the run's N, the gap is the ceiling minus the physics choice's upright rate.")
    for ev in evals:
        if not ev.prompts or ev.num_samples < 1:
            continue
        curves = {pool: best_of_n_curve(ev.prompts, pool, retargeters, ev.normalizer,
                                        ev.num_samples) for pool in ev.choices}
        name = CURVE_FIGURE if ev.source == "generated" else f"best_of_n_{ev.source}.png"
        single = {pool: arms["single"].upright for pool, arms in ev.summaries.items()}
        figures.best_of_n_figure(curves, single, out_dir / name,
                                 f"best-of-n ({ev.source} motion, {len(ev.prompts)} prompts)")
        lines += [f"![best-of-n, {ev.source}]({name})", ""]
        body = [[pool, str(p.n), p.physics_upright.text(), p.physics_pass.text(),
                 p.kinematic_upright.text(), p.oracle_upright.text(), _fmt(p.gap_to_ceiling)]
                for pool, pts in curves.items() for p in pts]
        lines += [f"**{ev.source}**", ""]
        lines += _table(("pool", "n", "physics: upright", "physics: PASS", "kinematic: upright",
                         "oracle any-of-n", "gap to ceiling"), body)
    return lines


def _category_rates(ev: SourceEvaluation, pool: str) -> dict[str, dict[str, Rate]]:
    arms = [a for a in ("single", "kinematic", "physics", "semantic") if a in _arms_of(ev)]
    by_category: dict[str, list[PromptChoice]] = {}
    for c in ev.choices[pool]:
        by_category.setdefault(c.prompt.category, []).append(c)
    return {cat: {arm: summarize(cs, arm).upright for arm in arms}
            for cat, cs in sorted(by_category.items())}


def _category_section(evals, out_dir: Path) -> list[str]:
    lines = _section("Upright by category")
    for ev in evals:
        if not ev.prompts:
            continue
        pool = primary_pool(ev)
        rates = _category_rates(ev, pool)
        name = (CATEGORY_FIGURE if ev.source == "generated"
                else f"upright_by_category_{ev.source}.png")
        figures.category_figure(rates, out_dir / name,
                                f"upright by category ({ev.source} motion, pool {pool})")
        arms = list(next(iter(rates.values())))
        lines += [f"![upright by category, {ev.source}]({name})", "",
                  f"**{ev.source}**, pool {pool}", ""]
        lines += _table(("category", *(ARM_TITLES[a] for a in arms)),
                        [[cat, *(r[a].text() for a in arms)] for cat, r in rates.items()])
    return lines


def _auroc_section(evals) -> list[str]:
    body = [[ev.source, a.name, f"n/a ({a.note})" if a.note else _fmt(a.auroc),
             f"{a.num_falls}/{a.num_samples}"]
            for ev in evals for a in fall_aurocs(ev.rows, ev.normalizer)]
    return _section("Kinematic features as fall predictors",
                    "AUROC for a fall (not upright) over every rollout that ran, each feature "
                    "sign-aligned so that 1 is a perfect predictor and 0.5 chance; the "
                    "combined score is the kinematic arm's (mean sign-aligned z-score).") + \
        _table(("source", "feature", "AUROC", "falls / rollouts"), body)


def _union_section(evals, retargeters) -> list[str]:
    names = {**{r: r for r in retargeters}, UNION: "any retargeter (union)"}
    body = [[ev.source, names[pool], rate([c.oracle_upright for c in cs]).text()]
            for ev in evals for pool, cs in ev.choices.items()]
    return _section("Retargeter union ceiling",
                    "Any sample upright under one retargeter, against any sample under any "
                    "of them.") + _table(("source", "retargeter", "any of N upright"), body)


def _low_pelvis_section(evals) -> list[str]:
    lines = _section("Low-pelvis prompts",
                     "Captions that ask for a low pelvis (sit, squat, kneel, bend, pick up) may "
                     "violate the pelvis-height part of the fall criterion by the motion itself; "
                     "the others are the upright-applicable prompts.")
    body = []
    for ev in evals:
        pool = primary_pool(ev)
        arms = _arms_of(ev)
        for label, low in (("low-pelvis", True), ("upright-applicable", False)):
            cs = [c for c in ev.choices[pool] if c.prompt.low_pelvis == low]
            body.append([ev.source, pool, label, str(len(cs)),
                         *(summarize(cs, a).upright.text() for a in arms)])
    arms = max((_arms_of(ev) for ev in evals), key=len)
    return lines + _table(("source", "pool", "prompts", "n", *(ARM_TITLES[a] for a in arms)), body)


def _semantic_section(evals, semantic: SemanticDistances) -> list[str]:
    lines = _section("Semantic-aware selection (beyond the paper)",
                     "Among the candidates of the best gate level whose e is within "
                     f"{SEMANTIC_E_TOLERANCE:.3f} rad of the best, the one whose executed "
                     f"motion matches best: {semantic.description}.")
    if not semantic.available:
        return lines + [f"Skipped: {semantic.skipped}", ""]
    body = []
    for ev in evals:
        for pool, cs in ev.choices.items():
            changed = [c for c in cs if c.chosen["physics"] is not None
                       and c.chosen["semantic"] is not None
                       and c.chosen["physics"].key != c.chosen["semantic"].key]

            def mean_of(arm, what, among=changed):
                vals = [what(c, c.chosen[arm]) for c in among if c.chosen[arm] is not None]
                vals = [v for v in vals if math.isfinite(v)]
                return sum(vals) / len(vals) if vals else math.nan

            def dist(c, o):
                return semantic.distances.get((c.prompt.source, c.prompt.prompt_id,
                                               o.candidate_index, o.retargeter), math.nan)

            up = {arm: rate([c.chosen[arm].upright for c in changed])
                  for arm in ("physics", "semantic")}
            body.append([
                ev.source, pool, f"{len(changed)}/{len(cs)}",
                up["physics"].text(), up["semantic"].text(),
                _fmt(mean_of("physics", lambda c, o: o.tracking_error)),
                _fmt(mean_of("semantic", lambda c, o: o.tracking_error)),
                _fmt(mean_of("physics", dist)), _fmt(mean_of("semantic", dist)),
                _fmt(mean_of("physics", dist, cs)), _fmt(mean_of("semantic", dist, cs))])
    u = semantic.unit
    return lines + _table(
        ("source", "pool", "prompts changed", "upright before (changed)",
         "upright after (changed)", "e before [rad]", "e after [rad]",
         f"distance before (changed) [{u}]", f"distance after (changed) [{u}]",
         f"distance before (all) [{u}]", f"distance after (all) [{u}]"), body)


def _excluded_section(evals) -> list[str]:
    lines = _section("Excluded prompts",
                     "Captions that ask for leaving the upright state (lying, crawling, rolling, "
                     "falling, push-ups, handstands): counted here, left out of every rate above.")
    for ev in evals:
        lines.append(f"- {ev.source}: {len(ev.excluded)} excluded"
                     + (": " + "; ".join(f"\"{p.caption}\"" for p in ev.excluded[:20])
                        + (" ..." if len(ev.excluded) > 20 else "") if ev.excluded else ""))
    return lines + [""]

