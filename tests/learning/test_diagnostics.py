"""The copycat probe: linear probes of what the inputs reveal about the previous action."""

import numpy as np
import pytest

from vtbench.learning.diagnostics import FEATURE_SETS, copycat_markdown, copycat_probe, ridge_r2


def test_ridge_r2_is_one_for_a_linear_target_and_near_zero_for_noise():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 5))
    y = np.stack([x @ [1.0, -2.0, 0.0, 0.5, 0.0], rng.normal(size=400), np.ones(400)], 1)
    r2 = ridge_r2(x[:300], y[:300], x[300:], y[300:])
    assert r2[0] > 0.99 and abs(r2[1]) < 0.1 and np.isnan(r2[2])


def test_the_probe_scores_every_feature_set_for_both_targets(probe_dataset, tmp_path):
    import shutil

    root = tmp_path / "probe"
    shutil.copytree(probe_dataset, root)
    (root / "norm_stats.json").unlink(missing_ok=True)
    with pytest.warns(UserWarning, match="no held-out"):
        rows = copycat_probe(root, "probe")
    assert [(r["target"], r["features"]) for r in rows] == [
        (t, f) for t in ("previous", "current") for f in FEATURE_SETS
    ]
    # On training windows a superset of features never fits worse (ridge, nearly unpenalised).
    by = {(r["target"], r["features"]): r["r2"] for r in rows}
    z = 2  # the probe moves in z
    assert by[("previous", "proprio+state+tactile")][z] >= by[("previous", "proprio")][z] - 1e-3
    table = copycat_markdown(rows)
    assert (
        table.startswith("| target | features | R2 x |")
        and "| previous action | tactile |" in table
    )
