"""Verifying episode files and dataset folders: ``vtbench data verify``.

A file is sound when it opens as HDF5, has the format's required attributes and groups, every
stream's data / timestamps / steps agree in length and lie on the control grid, the tactile
streams hold as many samples as the sensor's rate publishes over the episode, the image streams
one frame per camera period, and (``full``) every chunk reads back through HDF5's fletcher32
checksum; with ``checksums`` the file's sha256 must match the index. Temporary files (unfinished
writes) are listed and ignored.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vtbench.data.episode_file import (
    FORMAT,
    IMAGE_STREAMS,
    PER_STEP_STREAMS,
    REQUIRED_ATTRS,
    TACTILE_STREAMS,
    decode_attrs,
    sha256_file,
)
from vtbench.data.store import episode_files, load_index, temp_files
from vtbench.sensors.specs import TIME_EPS, next_publication


@dataclass
class VerifyReport:
    checked: int = 0
    ok: list[str] = field(default_factory=list)
    problems: dict[str, list[str]] = field(default_factory=dict)
    ignored_temp: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.problems

    def lines(self) -> Iterator[str]:
        for p in self.ignored_temp:
            yield f"ignored temporary file (unfinished episode): {p}"
        for name, msgs in self.problems.items():
            for m in msgs:
                yield f"CORRUPT {name}: {m}"
        verdict = "OK" if self.passed else "FAILED"
        yield f"{verdict}: {self.checked} file(s) checked, {len(self.problems)} with problems"


def expected_publications(n_steps: int, dt: float, rate_hz: float) -> int:
    """How many fields a sensor of ``rate_hz`` publishes over ``n_steps`` control steps.

    The sensor publishes at reset and then at the first control step at or after each time of its
    grid k / rate_hz (:func:`vtbench.sensors.specs.next_publication`), so its mean rate is the
    spec's (a 25 Hz GelSight Mini on a 60 Hz loop: 25 fields a second, two or three steps apart).
    """
    period = 1.0 / rate_hz
    count, next_publish = 1, next_publication(0.0, period)
    for k in range(1, n_steps + 1):
        t = k * dt
        if t + TIME_EPS >= next_publish:
            count += 1
            next_publish = next_publication(t, period)
    return count


def _read_all(ds, what: str, problems: list[str]) -> None:
    """Reads all of ``ds`` (HDF5 checks each chunk's fletcher32 sum); a failure is a problem."""
    try:
        ds[()]
    except Exception as exc:
        problems.append(f"{what}: {exc}")


def verify_episode(
    path: str | Path, expected_sha256: str | None = None, full: bool = True
) -> list[str]:
    """Problems found in one episode file (empty list: it is sound)."""
    import h5py

    path = Path(path)
    problems: list[str] = []
    if expected_sha256 is not None and sha256_file(path) != expected_sha256:
        problems.append("sha256 differs from the index (file changed or corrupted)")
    try:
        f = h5py.File(path, "r")
    except Exception as exc:
        return [*problems, f"cannot open as HDF5 (truncated or corrupt): {exc}"]
    try:
        try:
            attrs = decode_attrs(f.attrs)
        except Exception as exc:
            return [*problems, f"unreadable attributes: {exc}"]
        missing = [a for a in REQUIRED_ATTRS if a not in attrs]
        if missing:
            problems.append(f"missing attributes {missing}")
        if attrs.get("format") != FORMAT:
            problems.append(f"format attribute is {attrs.get('format')!r}, expected {FORMAT!r}")
        if attrs.get("complete") is not True and attrs.get("complete") != 1:
            problems.append("not marked complete")
        for group in ("streams", "sim"):
            if group not in f:
                problems.append(f"missing group /{group}")
        if problems:
            return problems
        n = int(attrs["n_steps"])
        dt = 1.0 / float(attrs["control_hz"])
        streams = f["streams"]
        expect = {name: n + 1 for name in PER_STEP_STREAMS}
        expect.update(action=n, reward=n)
        if "privileged" in streams:
            expect["privileged"] = n + 1
        spec = attrs.get("spec_kwargs") or {}
        if "wrench" in streams or spec.get("wrench") or spec.get("obs_mode") == "all":
            expect["wrench"] = n + 1  # the env gave the wrist wrench: every step records it
        for name in expect:
            if name not in streams:
                problems.append(f"missing stream {name!r}")
        for name in streams:
            g = streams[name]
            if not all(k in g for k in ("data", "timestamps", "step")):
                problems.append(f"stream {name!r} lacks data/timestamps/step")
                continue
            lens = {k: g[k].shape[0] for k in ("data", "timestamps", "step")}
            if len(set(lens.values())) != 1:
                problems.append(f"stream {name!r}: lengths differ {lens}")
                continue
            if name in expect and lens["data"] != expect[name]:
                problems.append(f"stream {name!r}: {lens['data']} samples, expected {expect[name]}")
            try:
                ts, st = g["timestamps"][()], g["step"][()]
            except Exception as exc:
                problems.append(f"stream {name!r}: unreadable timestamps/steps: {exc}")
                continue
            if len(st) and (np.any(np.diff(st) < 0) or st[0] < 0 or st[-1] > n):
                problems.append(f"stream {name!r}: steps not monotonic within [0, {n}]")
            if len(ts) and not np.allclose(ts, st * dt, atol=1e-9, rtol=0):
                problems.append(f"stream {name!r}: timestamps do not match step * dt")
            if name in TACTILE_STREAMS and len(st):
                rate = float(attrs["tactile_hz"])
                expected = expected_publications(n, dt, rate)
                if abs(len(st) - expected) > 1:
                    problems.append(
                        f"stream {name!r}: {len(st)} samples, {expected} expected at {rate:g} Hz "
                        f"on the {1 / dt:g} Hz control grid"
                    )
            if name in IMAGE_STREAMS:
                every = int(attrs["camera_every"])
                if lens["data"] != n // every + 1:
                    problems.append(
                        f"stream {name!r}: {lens['data']} frames, expected {n // every + 1} "
                        f"(one per {every} control steps)"
                    )
            if full:
                _read_all(
                    g["data"], f"stream {name!r}: data unreadable (checksum/truncation)", problems
                )
        if "state" not in f["sim"]:
            problems.append("missing /sim/state")
        else:
            ds = f["sim/state"]
            if ds.shape[0] != n + 1:
                problems.append(f"/sim/state has {ds.shape[0]} rows, expected {n + 1}")
            size = ds.attrs.get("size")
            if size is not None and ds.shape[1] != int(size):
                problems.append(f"/sim/state width {ds.shape[1]} != recorded size {size}")
            if full:
                _read_all(ds, "/sim/state unreadable (checksum/truncation)", problems)
        if "labels" in f:
            for name in f["labels"]:
                ds = f["labels"][name]
                if ds.shape[0] != n + 1:
                    problems.append(f"label {name!r}: {ds.shape[0]} samples, expected {n + 1}")
                elif full:
                    _read_all(ds, f"label {name!r} unreadable", problems)
    except Exception as exc:  # any other read error is a corrupt file
        problems.append(f"read error: {exc}")
    finally:
        f.close()
    return problems


def verify_dataset(root: str | Path, full: bool = True, checksums: bool = True) -> VerifyReport:
    """Checks every episode file under ``root`` (episodes/ and failures/)."""
    root = Path(root)
    report = VerifyReport()
    if not root.is_dir():
        report.problems[str(root)] = ["not a directory"]
        return report
    index = {e["file"]: e for e in load_index(root)} if checksums else {}
    report.ignored_temp = [p.relative_to(root).as_posix() for p in temp_files(root)]
    for path in episode_files(root, failures=True):
        rel = path.relative_to(root).as_posix()
        entry = index.get(rel)
        expected = entry.get("sha256") if entry else None
        probs = verify_episode(path, expected, full=full)
        report.checked += 1
        if probs:
            report.problems[rel] = probs
        else:
            report.ok.append(rel)
    return report
