"""``vtbench probe``: press, slide and twist an indenter on a pad and draw the marker fields."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from vtbench.sensors.specs import SENSORS


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("probe", help="draw the tactile field of a press, a slide and a twist (PNG)")
    p.add_argument("--sensor", default="xense", choices=sorted(SENSORS))
    p.add_argument("--indenter", default="flat", choices=["sphere", "flat", "cylinder"])
    p.add_argument("--force", type=float, default=2.0, help="normal force in N")
    p.add_argument("--out", type=Path, default=Path("probe.png"))
    p.set_defaults(func=run_probe)


def probe_fields(sensor: str, indenter: str, force: float) -> dict[str, np.ndarray]:
    from vtbench.sensors.probe import BenchConfig, ProbeBench

    bench = ProbeBench(BenchConfig(sensor=sensor, indenter=indenter))
    out = {}
    bench.reset(0)
    out[f"press {force:g} N"] = bench.press(force)
    bench.reset(0)
    out["slide +x 4 mm"] = bench.slide(force, 0.004, steps=40)[-1]
    bench.reset(0)
    out["twist +0.3 rad"] = bench.twist(force, 0.3, steps=40)[-1]
    return out


def draw_fields(
    fields: dict[str, np.ndarray], path: Path, title: str = "", columns: int | None = None
) -> Path:
    """Quiver arrows (x/y shear, exaggerated) over a heat map of the normal displacement, one
    panel per field, ``columns`` panels per row (default: one row)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ncols = columns or len(fields)
    nrows = -(-len(fields) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.2 * ncols, 4.6 * nrows), squeeze=False)
    vmax = max(float(f[..., 2].max()) for f in fields.values()) or 1.0
    for ax in axes.flat[len(fields) :]:
        ax.axis("off")
    for ax, (name, f) in zip(axes.flat, fields.items(), strict=False):
        rows, cols = f.shape[:2]
        im = ax.imshow(f[..., 2], cmap="magma", vmin=0, vmax=vmax, origin="lower")
        yy, xx = np.mgrid[:rows, :cols]
        # pad x (rows) is drawn vertically, pad y (columns) horizontally
        ax.quiver(
            xx,
            yy,
            f[..., 1],
            f[..., 0],
            color="cyan",
            angles="xy",
            scale_units="xy",
            scale=float(np.abs(f[..., :2]).max() or 1.0) / 1.5,
            width=0.006,
        )
        ax.set_title(name)
        ax.set_xlabel("column (pad y)")
        ax.set_ylabel("row (pad x)")
    fig.colorbar(im, ax=axes.ravel().tolist(), label="normal displacement u_z (mm)", shrink=0.8)
    if title:
        fig.suptitle(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_probe(args) -> int:
    fields = probe_fields(args.sensor, args.indenter, args.force)
    for name, f in fields.items():
        shear = np.linalg.norm(f[..., :2], axis=-1).max()
        print(f"{name:>16}: max u_z {f[..., 2].max():.3f} mm, max |u_xy| {shear:.3f} mm")
    title = f"{args.sensor} pad, {args.indenter} indenter"
    print(f"wrote {draw_fields(fields, args.out, title)}")
    return 0
