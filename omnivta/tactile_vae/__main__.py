"""``python -m vtbench.omnivta.tactile_vae train|table``: the TactileVAE's command line."""

from __future__ import annotations

import argparse
import json
import sys


def main(argv: list[str] | None = None) -> int:
    from vtbench.omnivta.tactile_vae import training

    parser = argparse.ArgumentParser(prog="python -m vtbench.omnivta.tactile_vae")
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train the TactileVAE on tactile clips (resumable)")
    t.add_argument("--model", default="tactile_vae", choices=training.MODELS)
    t.add_argument("--data", default=training.DEFAULT_DATA, help="root of the standard sets")
    t.add_argument("--out", default=None, help="run directory (default runs/train/MODEL)")
    t.add_argument("--steps", type=int, default=None, help="optimisation steps")
    t.add_argument("--resume", action="store_true", help="continue OUT/state.pt")
    t.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="override model.<field> or train.<field> (the ablations: --set model.decoder=grid, "
        "--set model.spatial_latent=false)",
    )
    t.add_argument("--no-progress", action="store_true")
    tb = sub.add_parser("table", help="the reconstruction table against PCA and PointNet-AE")
    tb.add_argument("--vae", default="runs/train/tactile_vae/model.pt")
    tb.add_argument("--pointnet", default="runs/train/pointnet/model.pt", help="'' to leave out")
    tb.add_argument("--data", default=training.DEFAULT_DATA, help="root of the standard sets")
    tb.add_argument("--out", default="leaderboard/components", help="directory of the table")
    args = parser.parse_args(argv)
    if args.command == "table":
        from vtbench.omnivta.tactile_vae.table import reconstruction_table, write_table

        try:
            doc = reconstruction_table(args.vae, args.pointnet or None, args.data)
        except (FileNotFoundError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"wrote {write_table(doc, args.out)}")
        return 0
    from vtbench.cli import parse_key_values
    from vtbench.learning.config import with_overrides

    try:
        overrides = parse_key_values(args.set, "--set")
        defaults = training.CONFIGS[args.model]()
        summary = training.train(
            model=args.model,
            out=args.out,
            data_root=args.data,
            steps=args.steps,
            resume=args.resume,
            config=with_overrides(defaults, "model", overrides),
            train_config=with_overrides(training.TRAIN_CONFIG, "train", overrides),
            progress=not args.no_progress,
        )
    except (FileNotFoundError, FileExistsError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
