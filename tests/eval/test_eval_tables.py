"""Success tables, Wilson intervals, metric tables, the figure and the video frames."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from vtbench.eval import plots, tables
from vtbench.eval.protocols import NOT_INSTALLED
from vtbench.eval.video import compose_frame, tactile_image


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [
        (5, 10, 0.2366, 0.7634),
        (8, 10, 0.4902, 0.9433),
        (0, 10, 0.0, 0.2775),
        (10, 10, 0.7225, 1.0),
        (0, 1, 0.0, 0.7935),
        (1, 1, 0.2065, 1.0),
        (81, 263, 0.2553, 0.3662),
    ],
)
def test_wilson_interval_known_values(k, n, lo, hi):
    a, b = tables.wilson_interval(k, n)
    assert a == pytest.approx(lo, abs=5e-5) and b == pytest.approx(hi, abs=5e-5)


def test_wilson_edge_cases():
    assert all(np.isnan(tables.wilson_interval(0, 0)))
    with pytest.raises(ValueError):
        tables.wilson_interval(3, 2)


def record(task, setting, i, success, fail=None, **kw):
    base = {
        "key": f"{task}/{setting}/{i}",
        "task": task,
        "setting": setting,
        "success": success,
        "fail": fail,
        "progress": 1.0 if success else 0.5,
        "steps": 10,
        "tangential_deformation_mean": 0.2,
        "tangential_deformation_max": 0.4,
        "deformation_max": 0.6,
        "perturbation_step": None,
        "contact_broken": None,
        "recovery_steps": None,
    }
    base.update(kw)
    return base


@pytest.fixture
def cells():
    recs = [record("wipe", "O", i, i < 8) for i in range(10)]
    recs += [
        record(
            "wipe",
            "P",
            i,
            i < 2,
            fail="sensor_damage" if i == 9 else None,
            perturbation_step=40,
            contact_broken=i < 6,
            recovery_steps=(10 + i) if i < 4 else None,
            tangential_deformation_max=0.4 + i / 10,
        )
        for i in range(10)
    ]
    columns = [("wipe", "O"), ("wipe", "G"), ("wipe", "P"), ("cut", "O")]
    return tables.cell_table(recs, columns, {("cut", "O"): NOT_INSTALLED})


def test_cell_table(cells):
    rows = cells.set_index("column")
    o, p = rows.loc["Wipe O"], rows.loc["Wipe P"]
    assert (o["n"], o["successes"], o["success_rate"]) == (10, 8, 0.8)
    assert o["ci_low"] == pytest.approx(0.4902, abs=1e-4)
    assert p["sensor_damage"] == 1 and p["sensor_damage_rate"] == pytest.approx(0.1)
    assert (p["perturbed"], p["contact_broken"], p["recovered"]) == (10, 6, 4)
    assert p["recovery_steps_mean"] == pytest.approx(11.5)
    assert p["tangential_deformation_max"] == pytest.approx(1.3)
    assert p["progress_mean"] == pytest.approx(0.6)
    assert rows.loc["Wipe G", "n"] == 0 and rows.loc["Wipe G", "note"] == "no episodes"
    assert rows.loc["Cut O", "note"] == NOT_INSTALLED


def test_markdown_csv_json(cells, tmp_path):
    md = tables.wide_success_markdown({"expert": cells})
    lines = md.splitlines()
    assert lines[0] == "| Method / setting | Wipe O | Wipe G | Wipe P | Cut O |"
    assert "0.80 [0.49, 0.94] (8/10)" in lines[2] and NOT_INSTALLED in lines[2]
    metrics = tables.metrics_markdown(cells)
    assert "6/10" in metrics and "11.5" in metrics and "0.10 [" in metrics
    prov = {
        "vtbench": "0.1.0",
        "git_commit": "abc",
        "mujoco": "4.0.1",
        "cpu_flags": "sse avx",
        "protocol": {"name": "paper", "version": 1, "hash": "f" * 64},
    }
    files = tables.write_tables(tmp_path, cells, "expert", prov)
    csv = pd.read_csv(files["table_csv"], comment="#")
    assert list(csv["column"]) == ["Wipe O", "Wipe G", "Wipe P", "Cut O"]
    assert csv.loc[0, "successes"] == 8
    assert "# mujoco: 4.0.1" in files["table_csv"].read_text()
    doc = json.loads(files["table_json"].read_text())
    assert doc["provenance"]["git_commit"] == "abc"
    assert doc["cells"][0]["ci_high"] == pytest.approx(0.9433, abs=1e-4)
    assert doc["cells"][1]["success_rate"] is None  # NaN becomes null
    assert "Provenance" in files["table_md"].read_text()
    assert "MuJoCo" in files["metrics_md"].read_text()
    back = tables.cells_frame(tables.table_records(cells))
    assert list(back["successes"]) == list(cells["successes"])


def test_a_cell_with_errored_episodes_says_so_in_every_output(tmp_path):
    recs = [record("wipe", "O", i, False, fail="worker_error", error="died") for i in range(4)]
    recs += [record("wipe", "P", i, i < 3) for i in range(4)]
    df = tables.cell_table(recs, [("wipe", "O"), ("wipe", "P")])
    files = tables.write_tables(tmp_path, df, "expert", {"git_commit": "abc"})
    errored, clean = "0.00 [0.00, 0.49] (0/4, 4 errors)", "0.75 [0.30, 0.95] (3/4)"
    md = files["table_md"].read_text()
    assert f"| {errored} | {clean} |" in md  # the paper-layout row
    assert "4 episode(s) errored" in md and "not failures of the agent" in md
    csv = pd.read_csv(files["table_csv"], comment="#").set_index("column")
    assert csv.loc["Wipe O", "success_text"] == errored and csv.loc["Wipe O", "errors"] == 4
    assert csv.loc["Wipe P", "success_text"] == clean
    cell = {c["column"]: c for c in json.loads(files["table_json"].read_text())["cells"]}
    assert cell["Wipe O"]["success_text"] == errored and cell["Wipe O"]["errors"] == 4
    one = tables.cell_table(recs[:1] + recs[4:5], [("wipe", "O")])
    assert tables.success_text(one.iloc[0], intervals=False) == "0.00 (0/1, 1 error)"


def test_figure(cells, tmp_path):
    other = cells.copy()
    other["successes"] = [5, 0, 1, 0]
    other["success_rate"] = [0.5, np.nan, 0.1, np.nan]
    path = plots.success_figure(
        {"expert": cells, "random": other},
        tmp_path / "fig.png",
        title="t",
        provenance={"mujoco": "4.0.1"},
    )
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_tactile_frames():
    field = np.zeros((35, 20, 3), np.float32)
    field[10:20, 5:15, 2] = 1.0
    field[10:20, 5:15, 1] = 0.5  # shear across the pad: arrows to the right
    img = tactile_image(field, cell_px=6)
    assert img.shape == (35 * 6, 20 * 6, 3) and img.dtype == np.uint8
    plain = tactile_image(field[..., :] * [1, 0, 1], cell_px=6)
    assert np.abs(img.astype(int) - plain).sum() > 0  # the arrows are drawn
    assert img[15 * 6, 10 * 6].sum() > img[2 * 6, 2 * 6].sum()  # the pressed area is brighter
    frame = compose_frame(np.zeros((60, 80, 3), np.uint8), img, img, "cap")
    assert frame.shape[0] == 60 and frame.shape[1] > 80 + 2 * 30


def test_stats_table_pools_episode_statistics_and_deciles():
    def rec(setting, ratio, force, deciles, stats):
        return {
            "task": "grasp",
            "setting": setting,
            "contact_ratio": ratio,
            "peak_pad_force_n": force,
            "contact_area_deciles": deciles,
            "stats": stats,
        }

    records = [
        rec("O", 0.5, 1.0, [3, 1] + [0] * 8, {"slip_mm": 0.2}),
        rec("O", 0.7, 2.0, [0, 4] + [0] * 8, {"slip_mm": 0.4}),
        rec("G", 0.1, 0.5, [0] * 10, {}),
    ]
    df = tables.stats_table(records, [("grasp", "O"), ("grasp", "G")])
    o, g = df.iloc[0], df.iloc[1]
    assert o["n"] == 2 and o["statistics"] == ["contact_ratio", "peak_pad_force_n", "slip_mm"]
    assert o["contact_ratio_mean"] == pytest.approx(0.6) and o["peak_pad_force_n_max"] == 2.0
    assert o["slip_mm_mean"] == pytest.approx(0.3) and o["slip_mm_max"] == 0.4
    assert o["area_deciles"] == [0.375, 0.625] + [0.0] * 8
    assert g["area_deciles"] is None  # no contact steps
    md = tables.stats_markdown(df.assign(column=["Grasp O", "Grasp G"]))
    assert "slip_mm 0.30 / 0.40" in md and "| Grasp G | 1 | 0.10 / 0.10 | 0.50 / 0.50 | – |" in md
    assert "| Grasp O | 0.38 | 0.62 |" in tables.deciles_markdown(
        df.assign(column=["Grasp O", "G"])
    )
