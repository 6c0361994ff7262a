"""The report's PNG figures (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the backend)
import numpy as np  # noqa: E402

from s3_eval.arms import ARM_TITLES, Rate  # noqa: E402
from s3_eval.curves import CurvePoint  # noqa: E402

ARM_COLOURS = {"single": "#9e9e9e", "kinematic": "#e69f00", "physics": "#0072b2",
               "strict": "#56b4e9", "oracle": "#009e73", "semantic": "#cc79a7"}


def _band(ax, xs, rates: Sequence[Rate], colour: str, label: str, style: str = "-o",
          band: bool = True) -> None:
    ax.plot(xs, [r.value for r in rates], style, color=colour, label=label, markersize=4)
    if band:
        ax.fill_between(xs, [r.interval[0] for r in rates], [r.interval[1] for r in rates],
                        color=colour, alpha=0.12, linewidth=0)


def best_of_n_figure(curves: Mapping[str, Sequence[CurvePoint]], single: Mapping[str, Rate],
                     path: Path, title: str) -> Path:
    """One panel per pool: the physics choice's upright and PASS rates and the kinematic
    choice's upright rate against n with Wilson 95 % bands, the oracle's (no band: under the
    paper criterion it is the physics upright curve), the single sample and the ceiling
    (oracle at the largest n) as horizontal lines."""
    pools = list(curves)
    fig, axes = plt.subplots(1, len(pools), figsize=(5.2 * len(pools), 4.8), squeeze=False,
                             sharey=True)
    for ax, pool in zip(axes[0], pools):
        pts = curves[pool]
        ns = [p.n for p in pts]
        _band(ax, ns, [p.physics_upright for p in pts], ARM_COLOURS["physics"],
              "physics best-of-n: upright")
        _band(ax, ns, [p.physics_pass for p in pts], ARM_COLOURS["physics"],
              "physics best-of-n: gate PASS", "--s")
        _band(ax, ns, [p.kinematic_upright for p in pts], ARM_COLOURS["kinematic"],
              "kinematic best-of-n: upright")
        _band(ax, ns, [p.oracle_upright for p in pts], ARM_COLOURS["oracle"],
              "oracle any-of-n upright", ":^", band=False)
        ceiling = pts[-1].oracle_upright.value
        ax.axhline(ceiling, color=ARM_COLOURS["oracle"], linewidth=0.8,
                   label=f"ceiling: oracle any of {ns[-1]}")
        if pool in single:
            ax.axhline(single[pool].value, color=ARM_COLOURS["single"], linestyle="-.",
                       linewidth=1.0, label="single sample")
        ax.set_title(f"pool: {pool} (ceiling {ceiling:.3f}, single "
                     f"{single[pool].value:.3f})" if pool in single else f"pool: {pool}",
                     fontsize=10)
        ax.set_xlabel("samples drawn n (first n)")
        ax.set_xticks(ns)
        ax.set_ylim(0.0, 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("rate over prompts")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8,
               frameon=False)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def category_figure(rates: Mapping[str, Mapping[str, Rate]], path: Path, title: str) -> Path:
    """Grouped bars: ``rates[category][arm]`` upright rate with Wilson 95 % error bars; the
    number of prompts under each category's name."""
    categories = list(rates)
    arms = list(dict.fromkeys(a for c in categories for a in rates[c]))
    width = 0.8 / max(len(arms), 1)
    x = np.arange(len(categories))
    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(categories) + 2.5), 4.4))
    for j, arm in enumerate(arms):
        vals = np.array([rates[c][arm].value for c in categories])
        lo = np.array([rates[c][arm].interval[0] for c in categories])
        hi = np.array([rates[c][arm].interval[1] for c in categories])
        ax.bar(x + (j - (len(arms) - 1) / 2) * width, vals, width,
               yerr=np.clip(np.vstack([vals - lo, hi - vals]), 0.0, None), capsize=2,
               color=ARM_COLOURS.get(arm, None), label=ARM_TITLES.get(arm, arm),
               error_kw={"linewidth": 0.8})
    counts = [next(iter(rates[c].values())).n for c in categories]
    ax.set_xticks(x, [f"{c}\n(n={n})" for c, n in zip(categories, counts)], fontsize=8)
    ax.set_ylim(0.0, 1.05)
    ax.set_ylabel("upright rate of the executed clip")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=len(arms),
              frameon=False)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
