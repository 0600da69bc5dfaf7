"""The privileged vector's layout: named fields, declared once per task.

``obs["privileged"]`` stays one flat float32 Box (what learned agents and data stores expect); its
meaning is a :class:`PrivilegedLayout` the task declares, builds the vector from
(:meth:`PrivilegedLayout.pack`) and documents on its page. Experts read fields by name
(:meth:`PrivilegedLayout.read`), so a reordered or extended vector cannot silently shift them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vtbench.core.errors import unknown_name


@dataclass(frozen=True)
class PrivilegedLayout:
    """Ordered named fields of the privileged vector, each with its shape.

    Build one with :meth:`parse`: ``PrivilegedLayout.parse("pos(3) yaw ridge(9,3)")``. A field
    without a shape is a scalar (read as a number).
    """

    fields: tuple[tuple[str, tuple[int, ...]], ...] = ()
    _slices: dict[str, slice] = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        slices, start = {}, 0
        for name, shape in self.fields:
            if name in slices:
                raise ValueError(f"privileged field {name!r} is declared twice")
            n = math.prod(shape)
            slices[name] = slice(start, start + n)
            start += n
        object.__setattr__(self, "_slices", slices)

    @classmethod
    def parse(cls, spec: str) -> PrivilegedLayout:
        """A layout from whitespace-separated fields in order: ``name`` (a scalar), ``name(n)`` (a
        vector of n values) or ``name(r,c)`` (a row-major r x c array)."""
        fields = []
        for token in spec.split():
            name, _, dims = token.partition("(")
            if not name.isidentifier() or (dims and not dims.endswith(")")):
                raise ValueError(
                    f"bad privileged field {token!r}: write name, name(n) or name(r,c)"
                )
            shape = tuple(int(d) for d in dims[:-1].split(",")) if dims else ()
            fields.append((name, shape))
        return cls(tuple(fields))

    @property
    def size(self) -> int:
        """Length of the flat vector."""
        return sum(math.prod(shape) for _, shape in self.fields)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.fields)

    def slice(self, name: str) -> slice:
        """Where field ``name`` lies in the flat vector."""
        if name not in self._slices:
            raise unknown_name("privileged field", name, self._slices)
        return self._slices[name]

    def columns(self, names) -> tuple[int, ...]:
        """The flat-vector indices of fields ``names``, in the order named (an unknown name is
        an error listing the layout's)."""
        return tuple(i for name in names for i in range(*self.slice(name).indices(self.size)))

    def pack(self, **values) -> np.ndarray:
        """The flat vector (float64) of every field's value, in the declared order."""
        if values.keys() != self._slices.keys():
            missing = sorted(self._slices.keys() - values.keys())
            extra = sorted(values.keys() - self._slices.keys())
            raise ValueError(
                f"privileged values must name every field once: missing {missing}, unknown {extra}"
            )
        parts = []
        for name, shape in self.fields:
            part = np.asarray(values[name], float).reshape(-1)
            if part.size != math.prod(shape):
                raise ValueError(
                    f"privileged field {name!r} has {part.size} values, its shape is {shape}"
                )
            parts.append(part)
        return np.concatenate(parts) if parts else np.zeros(0)

    def read(self, vector: np.ndarray) -> dict:
        """Field name -> value of a flat vector: scalars as numbers, the rest as arrays (views)."""
        if len(vector) != self.size:
            raise ValueError(f"privileged vector has {len(vector)} values, the layout {self.size}")
        out = {}
        for name, shape in self.fields:
            s = self._slices[name]
            out[name] = vector[s.start] if not shape else vector[s].reshape(shape)
        return out
