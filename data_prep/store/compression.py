"""How point datasets are compressed and chunked; the default is chosen by `egoflow bench store`."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Compression:
    """HDF5 filter settings for the per-point datasets (pc1, flow, pc2, masks).

    ``chunk_rows=None`` stores each dataset as one chunk (a pair is always read whole);
    pose, proj and other small arrays are always stored contiguous and uncompressed.
    """

    codec: str | None = None    # None, "gzip" or "lzf" (both built into every h5py)
    level: int | None = None    # gzip level 1-9
    shuffle: bool = False       # byte shuffle before the codec (helps float32: exponent bytes line up)
    chunk_rows: int | None = None

    @property
    def name(self) -> str:
        codec = "none" if self.codec is None else self.codec + (str(self.level) if self.level else "")
        shuffle = "+shuffle" if self.shuffle else ""
        chunks = "one chunk" if self.chunk_rows is None else f"{self.chunk_rows}-row chunks"
        return f"{codec}{shuffle}, {chunks}"

    def dataset_options(self, shape: tuple[int, ...]) -> dict:
        """Keyword arguments for ``h5py.Group.create_dataset`` for an array of this shape."""
        if self.codec is None and not self.shuffle:
            return {}
        rows = shape[0] if self.chunk_rows is None else min(self.chunk_rows, shape[0])
        options: dict = {"chunks": (max(rows, 1),) + tuple(shape[1:]), "shuffle": self.shuffle}
        if self.codec is not None:
            options["compression"] = self.codec
            if self.codec == "gzip" and self.level is not None:
                options["compression_opts"] = self.level
        return options


NO_COMPRESSION = Compression()
# Placeholder until the benchmark decides (see README "HDF5 pair store").
DEFAULT_COMPRESSION = Compression("gzip", 1, shuffle=True, chunk_rows=None)
