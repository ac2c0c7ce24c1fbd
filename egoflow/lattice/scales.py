"""The table of lattice scales: scale factor, blur radius and correlation radii per scale."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence, Union

from egoflow.base.presets import load_preset

_FIELDS = ("scale_factor", "blur_radius", "corr_displacement_radius", "corr_patch_radius")


@dataclass(frozen=True)
class ScaleSpec:
    """One scale. Radii count lattice steps; -1 = no correlation at this scale."""

    scale_factor: float
    blur_radius: int
    corr_displacement_radius: int = -1
    corr_patch_radius: int = -1

    def __post_init__(self) -> None:
        if not self.scale_factor > 0:
            raise ValueError(f"scale_factor must be > 0, got {self.scale_factor!r}")
        for name in _FIELDS[1:]:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool):
                raise ValueError(f"{name} must be an integer, got {value!r}")
        if self.blur_radius < 0:
            raise ValueError(f"blur_radius must be >= 0, got {self.blur_radius}")
        d, p = self.corr_displacement_radius, self.corr_patch_radius
        if (d < 0) != (p < 0) or min(d, p) < -1:
            raise ValueError(
                f"correlation radii must both be >= 0 or both -1, got displacement {d}, patch {p}"
            )

    @property
    def has_correlation(self) -> bool:
        return self.corr_displacement_radius >= 0

    @property
    def max_offset_steps(self) -> int:
        """Largest filter reach in lattice steps (sets the key-packing margin)."""
        reach = self.corr_displacement_radius + self.corr_patch_radius if self.has_correlation else 0
        return max(self.blur_radius, reach)


RowLike = Union[ScaleSpec, Mapping[str, Any], Sequence[float]]


def _spec(row: RowLike) -> ScaleSpec:
    if isinstance(row, ScaleSpec):
        return row
    if isinstance(row, Mapping):
        unknown = set(row) - set(_FIELDS)
        if unknown:
            raise ValueError(f"unknown scale field(s) {sorted(unknown)}; expected {list(_FIELDS)}")
        values = dict(row)
    else:  # a scales_filter_map row: (f, blur radius, displacement radius, patch radius)
        if not 2 <= len(row) <= 4:
            raise ValueError(f"a scale row has 2 to 4 numbers (f, blur, disp, patch), got {list(row)}")
        values = dict(zip(_FIELDS, row))
    for name in _FIELDS[1:]:
        if name in values:
            value = values[name]
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            values[name] = value
    values["scale_factor"] = float(values["scale_factor"])
    return ScaleSpec(**values)


@dataclass(frozen=True)
class ScaleTable:
    """The scales of a lattice pyramid, finest first."""

    specs: tuple[ScaleSpec, ...]

    def __post_init__(self) -> None:
        if not self.specs:
            raise ValueError("a scale table needs at least one scale")

    @classmethod
    def from_rows(cls, rows: Iterable[RowLike]) -> "ScaleTable":
        """From ScaleSpecs, dicts with ScaleSpec's field names, or (f, blur, disp, patch) rows."""
        specs = []
        for i, row in enumerate(rows):
            try:
                specs.append(_spec(row))
            except (ValueError, TypeError, KeyError) as exc:
                raise ValueError(f"scale {i}: {exc}") from None
        return cls(tuple(specs))

    @classmethod
    def from_yaml(cls, path: Union[str, Path]) -> "ScaleTable":
        """From a preset name of configs/lattice (``paper``) or a YAML file with a top-level ``scales:`` list."""
        document = load_preset("lattice", path)   # ConfigError (a ValueError) naming the file
        if not isinstance(document.get("scales"), list):
            raise ValueError(f"{path}: expected a mapping with a 'scales' list")
        try:
            return cls.from_rows(document["scales"])
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    def __len__(self) -> int:
        return len(self.specs)

    def __getitem__(self, s: int) -> ScaleSpec:
        return self.specs[s]

    def __iter__(self) -> Iterator[ScaleSpec]:
        return iter(self.specs)


# The paper's 7 scales (configs/lattice/paper.yaml): f = 3, 2, 1, 0.5, 0.25, 0.125, 0.0625,
# blur radius 1 everywhere, correlation radii 1/1 at scales 2..6.
PAPER_SCALES: ScaleTable = ScaleTable.from_yaml("paper")
