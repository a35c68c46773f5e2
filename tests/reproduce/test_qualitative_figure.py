"""The qualitative figure (issue 19): only turning / curved scenes, other vehicles drawn, both axes labelled,
a legend in every panel."""

from __future__ import annotations

import numpy as np
import pytest

from geovla_core.quickstart.figures import draw_turning_figures, turning_indices
from geovla_core.reproduce.figures import is_turning_or_curved


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    from geovla_core.testing import scene_dataset

    return scene_dataset(tmp_path_factory.mktemp("scenes"), 24, split="train")


def test_turning_figure_panels(scenes, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.figure

    chosen = turning_indices(scenes, range(len(scenes)), 3)
    assert chosen and all(is_turning_or_curved(scenes.scene(i, load_image=False).expert) for i in chosen)
    straight = [i for i in range(len(scenes)) if not is_turning_or_curved(scenes.scene(i, load_image=False).expert)]
    assert straight and not set(straight) & set(chosen)

    seen = []
    real_savefig = matplotlib.figure.Figure.savefig

    def spy(fig, *a, **k):
        seen.append(fig)
        return real_savefig(fig, *a, **k)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    preds = {m: {scenes.scene(i, load_image=False).token: scenes.scene(i, load_image=False).expert for i in chosen}
             for m in ("DynVLA", "DynVLA + Geo-VLA")}
    paths = draw_turning_figures(scenes, range(len(scenes)), preds, tmp_path, 3)
    assert [p.name for p in paths] == ["turning_dynvla.png"] and paths[0].stat().st_size > 0
    axes = seen[0].axes
    assert len(axes) == 2 * len(chosen)
    for ax in axes:
        assert ax.get_xlabel() and ax.get_ylabel(), "every panel labels both axes"
        assert ax.get_legend() is not None, "every panel has its legend"
    bev = axes[1::2]
    labels = {t.get_text() for ax in bev for t in ax.get_legend().get_texts()}
    assert {"expert", "DynVLA", "DynVLA + Geo-VLA"} <= labels
    has_agents = [scenes.scene(i, load_image=False).agents.num_agents > 0 for i in chosen]
    if any(has_agents):
        assert "other vehicles" in labels
