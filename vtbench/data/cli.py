"""``vtbench collect`` and ``vtbench data verify|index|label|replay|export|stats`` (see vtbench.cli).

Heavy imports (h5py, torch, minari, pyarrow) happen inside the commands, so ``vtbench --help``
stays fast and works without the data extras installed.
"""

from __future__ import annotations

import argparse

from vtbench.cli import cli_error as _err
from vtbench.cli import parse_key_values


def add_commands(sub) -> None:
    c = sub.add_parser(
        "collect",
        help="collect scripted-expert demonstrations into a native multi-rate dataset",
        description="Collects N successful expert episodes per object (resumable: re-run the same "
        "command to continue after an interruption). Episodes go to "
        "OUT/episodes/<object>/<embodiment>/<index>.h5.",
    )
    c.add_argument("--task", required=True, help="task family (vtbench list envs)")
    c.add_argument(
        "--objects",
        default="train",
        help="train | eval | all | comma-separated object names (default train)",
    )
    c.add_argument("--episodes", type=int, default=150, help="successful episodes per object")
    c.add_argument("--out", required=True, help="dataset directory")
    c.add_argument("--workers", type=int, default=1, help="worker processes (forkserver)")
    c.add_argument(
        "--embodiment",
        default="xarm7",
        choices=("xarm7", "tacumi", "both"),
        help="both: alternate xarm7 / tacumi by episode index",
    )
    c.add_argument(
        "--recovery-fraction",
        type=float,
        default=0.0,
        metavar="F",
        help="fraction of episodes perturbed (vertical displacement / push) for recovery labels",
    )
    c.add_argument(
        "--dart-noise",
        type=float,
        default=0.0,
        metavar="S",
        help="DART: execute the expert's translation plus N(0, S) noise (normalised units) and "
        "record its own action as the expert_action label",
    )
    c.add_argument(
        "--dart-gripper-noise",
        type=float,
        default=0.0,
        metavar="S",
        help="DART: add N(0, S) noise to the executed gripper command as well",
    )
    c.add_argument(
        "--keep-failures",
        action="store_true",
        help="also store failed attempts under OUT/failures/",
    )
    c.add_argument(
        "--max-attempts", type=int, default=20, help="seeds tried per slot before giving up on it"
    )
    c.add_argument("--sensor", default="xense", help="tactile sensor (vtbench list sensors)")
    c.add_argument("--image-size", type=int, default=96)
    c.add_argument("--obs-mode", default="rgb_tactile", choices=("tactile", "rgb_tactile", "all"))
    c.add_argument(
        "--max-episode-steps", type=int, default=None, help="override the task's episode length"
    )
    c.add_argument(
        "--seed-base",
        type=int,
        default=0,
        help="offset of the collection seeds (must keep them outside the eval range)",
    )
    c.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra env/task kwarg (VALUE parsed as JSON if it can be)",
    )
    c.add_argument("--limit", type=int, default=None, help="collect at most N slots now")
    c.add_argument("--no-label", action="store_true", help="skip the recovery labelling pass")
    c.add_argument("--no-progress", action="store_true")
    c.set_defaults(func=cmd_collect)

    d = sub.add_parser("data", help="verify, label, replay, export and summarise datasets")
    dsub = d.add_subparsers(dest="data_command", metavar="ACTION")
    dsub.required = True

    v = dsub.add_parser("verify", help="check every episode file (exit 1 naming a bad file)")
    v.add_argument("dir")
    v.add_argument("--quick", action="store_true", help="do not read every chunk")
    v.add_argument("--no-checksums", action="store_true", help="skip the index sha256 check")
    v.set_defaults(func=cmd_verify)

    i = dsub.add_parser("index", help="rebuild index.jsonl from the episode files")
    i.add_argument("dir")
    i.set_defaults(func=cmd_index)

    lab = dsub.add_parser("label", help="estimate tactile bands and write recovery labels")
    lab.add_argument("dir")
    lab.add_argument(
        "--percentiles", type=float, nargs=2, default=(2.5, 97.5), metavar=("LO", "HI")
    )
    lab.set_defaults(func=cmd_label)

    r = dsub.add_parser(
        "replay",
        help="regenerate streams from the stored states (another sensor / camera)",
        description="Replays every episode from its stored simulator states. With --out, writes a "
        "re-rendered dataset (e.g. --sensor gelsight_mini --image-size 128); with "
        "--check, verifies that the original settings reproduce the stored streams "
        "bitwise (exit 1 otherwise).",
    )
    r.add_argument("dir")
    r.add_argument("--sensor", default=None)
    r.add_argument("--image-size", type=int, default=None)
    r.add_argument("--obs-mode", default=None, choices=("tactile", "rgb_tactile", "all"))
    r.add_argument("--out", default=None, help="new dataset directory")
    r.add_argument("--check", action="store_true")
    r.add_argument("--workers", type=int, default=1)
    r.add_argument("--failures", action="store_true", help="include failures/")
    r.add_argument("--limit", type=int, default=None, help="only the first N episodes")
    r.add_argument("--no-progress", action="store_true")
    r.set_defaults(func=cmd_replay)

    e = dsub.add_parser("export", help="export to Minari or the LeRobotDataset v3 layout")
    e.add_argument("dir")
    e.add_argument("--format", required=True, choices=("minari", "lerobot"))
    e.add_argument("--out", required=True)
    e.add_argument(
        "--dataset-id", default=None, help="Minari id (default vtbench/<task>-expert-v0)"
    )
    e.add_argument(
        "--images",
        action="store_true",
        help="Minari: include camera frames (held between 15 Hz renders)",
    )
    e.add_argument("--failures", action="store_true", help="include failures/")
    e.add_argument("--overwrite", action="store_true")
    e.set_defaults(func=cmd_export)

    s = dsub.add_parser("stats", help="per-family statistics: CSV, JSON and a PNG figure")
    s.add_argument("dirs", nargs="+", help="datasets, or folders holding datasets")
    s.add_argument("--out", default=None, help="output folder (default: the first DIR)")
    s.add_argument("--windows-per-episode", type=int, default=8)
    s.set_defaults(func=cmd_stats)

    b = dsub.add_parser(
        "build",
        help="build the standard demonstration sets of a recipe (resumable), verified, manifested",
        description="Collects every family of the recipe (vtbench/data/recipes/NAME.json) with "
        "vtbench collect, verifies every file and writes ROOT/<family>/manifest.json (episode "
        "sha256s, sizes, times) and ROOT/manifest.json. Re-run the same command to resume.",
    )
    b.add_argument("--recipe", default="standard", help="recipe name or JSON file")
    b.add_argument("--families", default=None, help="comma-separated subset (default: all)")
    b.add_argument("--root", default=None, help="output folder (default runs/data/<recipe>)")
    b.add_argument("--workers", type=int, default=1, help="collection worker processes")
    b.add_argument("--no-progress", action="store_true")
    b.set_defaults(func=cmd_build)


def cmd_collect(args) -> int:
    from vtbench.data.collect import CollectConfig, SeedOverlapError, collect

    try:
        env_kwargs = parse_key_values(args.set, "--set")
    except ValueError as exc:
        return _err(str(exc))
    cfg = CollectConfig(
        task=args.task,
        out=args.out,
        objects=args.objects,
        episodes=args.episodes,
        workers=args.workers,
        embodiment=args.embodiment,
        recovery_fraction=args.recovery_fraction,
        dart_noise=args.dart_noise,
        dart_gripper_noise=args.dart_gripper_noise,
        keep_failures=args.keep_failures,
        max_attempts=args.max_attempts,
        sensor=args.sensor,
        image_size=args.image_size,
        obs_mode=args.obs_mode,
        max_episode_steps=args.max_episode_steps,
        seed_base=args.seed_base,
        env_kwargs=env_kwargs,
        progress=not args.no_progress,
        label=not args.no_label,
        limit=args.limit,
    )
    try:
        summary = collect(cfg)
    except SeedOverlapError as exc:
        return _err(str(exc))
    except (ValueError, KeyError, RuntimeError) as exc:
        return _err(str(exc))
    print(
        f"{summary.new} new episode(s), {summary.already_done} already done, "
        f"{len(summary.gave_up)} slot(s) given up, {summary.attempts} attempt(s), "
        f"{summary.failures_kept} failure(s) kept; {summary.seconds:.1f} s "
        f"({summary.episodes_per_minute:.1f} episodes/min) -> {summary.out}"
    )
    if summary.gave_up:
        print("given up (retry with a larger --max-attempts): " + ", ".join(summary.gave_up[:20]))
    if summary.exhausted:
        print(
            f"{len(summary.exhausted)} slot(s) skipped: an earlier run used up their seeds "
            f"(a larger --max-attempts retries them)"
        )
    return 0


def cmd_verify(args) -> int:
    from vtbench.data.verify import verify_dataset

    report = verify_dataset(args.dir, full=not args.quick, checksums=not args.no_checksums)
    for line in report.lines():
        print(line)
    return 0 if report.passed else 1


def cmd_build(args) -> int:
    from vtbench.data.build import build, load_recipe, report_table

    recipe = load_recipe(args.recipe)
    families = [f for f in (args.families or "").split(",") if f] or None
    top = build(recipe, families, args.root, args.workers, progress=not args.no_progress)
    print(report_table(top))
    return 0


def cmd_index(args) -> int:
    from vtbench.data.store import rebuild_index

    entries = rebuild_index(args.dir, reuse=False)
    print(f"index.jsonl rebuilt: {len(entries)} file(s)")
    return 0


def cmd_label(args) -> int:
    from vtbench.data.labels import label_dataset

    s = label_dataset(args.dir, percentiles=tuple(args.percentiles))
    for key, band in s["bands"].items():
        lo, hi = band["load_mm"]
        print(
            f"{key}: load band [{lo:.3g}, {hi:.3g}] mm, shear <= {band['shear_max_mm']:.3g} mm "
            f"({band['episodes']} normal episodes, {band['samples']} contact steps)"
        )
    print(
        f"labelled {s['labelled']}, unchanged {s['unchanged']}, without a band {s['no_band']}; "
        f"recovery steps {s['recovery_steps']}, out-of-band steps {s['out_of_band_steps']} "
        f"of {s['steps']}"
    )
    return 0


def cmd_replay(args) -> int:
    from vtbench.data.replay import replay_dataset

    try:
        reports = replay_dataset(
            args.dir,
            out=args.out,
            sensor=args.sensor,
            image_size=args.image_size,
            obs_mode=args.obs_mode,
            check=args.check,
            workers=args.workers,
            failures=args.failures,
            limit=args.limit,
            progress=not args.no_progress,
        )
    except ValueError as exc:
        return _err(str(exc))
    if args.check:
        for r in reports:
            print(r.summary())
        bad = [r for r in reports if not r.passed]
        print(
            f"{'OK' if not bad else 'FAILED'}: {len(reports) - len(bad)}/{len(reports)} "
            f"episode(s) reproduced"
        )
        return 1 if bad else 0
    print(f"replayed {len(reports)} episode(s) -> {args.out}")
    return 0


def cmd_export(args) -> int:
    from vtbench.data import export

    try:
        if args.format == "minari":
            dataset_id = export.export_minari(
                args.dir, args.out, args.dataset_id, args.images, args.failures, args.overwrite
            )
            print(
                f"Minari dataset {dataset_id} written under {args.out} (load it with "
                f"MINARI_DATASETS_PATH={args.out} and minari.load_dataset({dataset_id!r}))"
            )
        else:
            out = export.export_lerobot(
                args.dir, args.out, failures=args.failures, overwrite=args.overwrite
            )
            print(f"LeRobotDataset v3 layout written to {out}")
    except (FileExistsError, ValueError) as exc:
        return _err(str(exc))
    return 0


def cmd_stats(args) -> int:
    from pathlib import Path

    from vtbench.data.stats import write_statistics

    out = Path(args.out or args.dirs[0])
    try:
        stats = write_statistics(args.dirs, out, args.windows_per_episode)
    except ValueError as exc:
        return _err(str(exc))
    for task, f in stats["families"].items():
        paper = f" (paper {f['paper_contact_ratio']:.2f})" if f["paper_contact_ratio"] else ""
        lo, hi = f["area_peak_decile"]
        print(
            f"{task}: {f['trajectories']} trajectories, contact ratio "
            f"{f['contact_ratio_mean']:.2f} +- {f['contact_ratio_std']:.2f}{paper}, "
            f"contact area {f['area_lowest_decile']:.0%} in the lowest decile, peak "
            f"{lo:.0%}-{hi:.0%}"
        )
    print(f"wrote {out / 'stats.csv'}, {out / 'stats.json'}, {out / 'stats.png'}")
    return 0


def main(argv=None) -> int:  # pragma: no cover - for `python -m vtbench.data.cli`
    p = argparse.ArgumentParser(prog="vtbench")
    add_commands(p.add_subparsers(dest="command", required=True))
    args = p.parse_args(argv)
    return int(args.func(args) or 0)
