"""The study report's figures with few and with many variants (legend placement, styles)."""

from __future__ import annotations

import warnings

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from tcopc_ros.study.report import (  # noqa: E402
    _figure_distributions,
    _linestyle,
    _variant_legend,
)
from tcopc_ros.study.spec import MAX_VARIANTS  # noqa: E402


@pytest.mark.parametrize("count, inside", [(3, True), (34, False)])
def test_the_variants_legend_fits(count, inside):
    fig, ax = plt.subplots(figsize=(10, 3))
    for i in range(count):
        ax.plot([0, 1], [i, i], label=f"variant-{i}")
    rect = _variant_legend(fig, ax)
    if inside:
        assert ax.get_legend() is not None and not fig.legends and rect == (0, 0, 1, 1)
    else:       # below the axes, the figure taller by the legend's rows
        assert ax.get_legend() is None and len(fig.legends[0].get_texts()) == count
        assert fig.get_size_inches()[1] > 3.0 and 0.0 < rect[1] < 0.5
    plt.close(fig)


def test_every_variant_a_study_may_have_gets_its_own_line():
    assert _linestyle(0) == _linestyle(9) != _linestyle(10) == _linestyle(19)
    lines = {(i % 10, str(_linestyle(i))) for i in range(MAX_VARIANTS)}    # colour C{i % 10}
    assert len(lines) == MAX_VARIANTS


def test_a_study_of_34_variants_draws_without_layout_warnings(tmp_path):
    rng = np.random.default_rng(3)
    variants = [f"variant-{i}" for i in range(34)]
    rows = [{"variant": v, "braked_fraction": float(rng.random()),
             "sync_error_worst": float(10 ** rng.uniform(-3, 1))}
            for v in variants for _ in range(20)]
    path = tmp_path / "distributions.png"
    with warnings.catch_warnings():
        warnings.simplefilter("error")      # e.g. "Tight layout not applied"
        _figure_distributions(rows, variants, ["braked_fraction", "sync_error_worst"], path)
    assert path.stat().st_size > 0
