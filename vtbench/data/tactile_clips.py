"""Tactile clips: short runs of marker fields, for models of touch alone.

Tactile autoencoders, tactile predictors and their baselines learn from the fields of the pads
without the rest of an episode. A *source* is one pad's field at every control step of one
interaction, (T, rows, cols, 3) in mm, as the policy observes it (a slower sensor's field held
between publications); a *clip* is ``frames`` consecutive steps of a source, starting every
``stride`` steps. Sources come from

- demonstrations (:func:`demonstration_sources`): both pads of a share of a family's standard
  episodes, cut to the span in which the pad touches something (the approach, where every field
  is the sensor's noise, would otherwise be most of the data);
- the probe bench (:func:`probe_sources`): scripted presses, slides and twists of indenters no
  demonstration touches (:func:`vtbench.sensors.probe.random_session`), on any sensor.

Sensors have different lattices (35 x 20 Xense, 20 x 20 Tac3D, 9 x 7 GelSight Mini), so a batch
(:meth:`TactileClips.collate`) is a dict of one tensor per sensor.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from vtbench.data import episode_file
from vtbench.data.torch_dataset import dataset_files

PAD_KEYS = ("tactile_left", "tactile_right")
CONTACT_MM = 0.05  # a field touches something when a marker moves this far (10x the noise)
MARGIN_STEPS = 8  # steps kept before the first and after the last touching field


@dataclass(frozen=True)
class ClipSource:
    """One pad's field over one interaction: ``fields`` (T, rows, cols, 3) mm; ``origin`` the
    family it comes from (or ``"probe"``); ``name`` where it was read or how it was made;
    ``embodiment`` the hand that carried the pad (``"bench"`` on the probe bench)."""

    sensor: str
    origin: str
    name: str
    fields: np.ndarray
    embodiment: str = "bench"


def touching_span(fields: np.ndarray, margin: int = MARGIN_STEPS) -> slice | None:
    """The steps from ``margin`` before the first touching field to ``margin`` after the last."""
    touching = np.flatnonzero(np.abs(fields).max(axis=(1, 2, 3)) > CONTACT_MM)
    if not len(touching):
        return None
    return slice(max(0, touching[0] - margin), min(len(fields), touching[-1] + 1 + margin))


def demonstration_sources(
    root: str | Path, split: str = "train", every: int = 5, limit: int | None = None
) -> list[ClipSource]:
    """Both pads of every ``every``-th episode of a dataset's ``split`` (sorted by file; 5: 20%
    of them, the paper's share), cut to their touching spans; ``limit`` caps the episodes."""
    files = dataset_files(root, split)[:: max(1, int(every))]
    if limit is not None:
        files = files[: int(limit)]
    out = []
    for path in files:
        ep = episode_file.load_episode(path, PAD_KEYS, state=False)
        sensor = str(ep.attrs["sensor_spec"]["name"])
        steps = np.arange(ep.n_steps)
        for key in PAD_KEYS:
            if key not in ep.streams:
                continue
            fields = ep.streams[key].at(steps).astype(np.float32)
            span = touching_span(fields)
            if span is not None:
                rel = Path(path).relative_to(root).as_posix()
                origin, hand = str(ep.attrs["task"]), str(ep.attrs["embodiment"])
                out.append(ClipSource(sensor, origin, f"{rel}:{key}", fields[span], hand))
    return out


def probe_sources(sensor: str, seeds: Iterable[int]) -> list[ClipSource]:
    """One probe-bench session per seed on ``sensor`` (the left pad, 80 steps each)."""
    from vtbench.sensors.probe import random_session

    return [
        ClipSource(sensor, "probe", f"probe/{sensor}/{s}", random_session(sensor, int(s)))
        for s in seeds
    ]


class TactileClips(Dataset):
    """Clips of ``frames`` steps every ``stride`` steps of each source; ``ds[i]`` is
    ``{"sensor": name, "frames": (frames, rows, cols, 3) float32 tensor}``."""

    def __init__(self, sources: list[ClipSource], frames: int = 8, stride: int = 4):
        if not sources:
            raise ValueError("no tactile sources to cut clips from")
        self.sources = list(sources)
        self.frames, self.stride = int(frames), int(stride)
        self.index = [
            (i, t)
            for i, src in enumerate(self.sources)
            for t in range(0, len(src.fields) - self.frames + 1, self.stride)
        ]
        if not self.index:
            raise ValueError(f"every source is shorter than {self.frames} steps")

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, idx: int) -> dict:
        i, t = self.index[idx]
        src = self.sources[i]
        frames = torch.from_numpy(np.ascontiguousarray(src.fields[t : t + self.frames]))
        return {"sensor": src.sensor, "frames": frames}

    @staticmethod
    def collate(samples: list[dict]) -> dict[str, torch.Tensor]:
        """A batch: per sensor (sorted by name), its clips stacked (B_s, frames, rows, cols, 3)."""
        groups: dict[str, list[torch.Tensor]] = {}
        for s in samples:
            groups.setdefault(s["sensor"], []).append(s["frames"])
        return {k: torch.stack(groups[k]) for k in sorted(groups)}

    @property
    def sensors(self) -> tuple[str, ...]:
        return tuple(sorted({s.sensor for s in self.sources}))

    def indices(self, origin: str | None = None, sensor: str | None = None) -> np.ndarray:
        """The clips whose source has this origin and / or sensor."""
        return np.array(
            [
                k
                for k, (i, _) in enumerate(self.index)
                if (origin is None or self.sources[i].origin == origin)
                and (sensor is None or self.sources[i].sensor == sensor)
            ],
            dtype=np.int64,
        )

    def all_fields(self) -> np.ndarray:
        """Every step of every source, flattened to (N, 3) marker displacements (for scales)."""
        return np.concatenate([s.fields.reshape(-1, 3) for s in self.sources])

    def summary(self) -> dict:
        """Clips per origin and sensor (recorded in checkpoints and tables)."""
        out: dict[str, int] = {}
        for i, _ in self.index:
            src = self.sources[i]
            key = f"{src.origin}/{src.sensor}"
            out[key] = out.get(key, 0) + 1
        return dict(sorted(out.items()))
