"""How point datasets are compressed and chunked; the default is chosen by `egoflow bench store`."""

from __future__ import annotations

import re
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
# Chosen with `egoflow bench store` (2-core CPU, warm cache): byte shuffle + gzip is 1.7x smaller
# than raw float32 on a ~320k-point FlyingThings3D-like pair and 2.0x on a KITTI-like one; lzf+shuffle
# only 1.5-1.6x. Level 4 is within 1% of level 9's size and writes faster; decompression costs about
# the same at every level (~27 ms for a 320k-point pair, ~3.4 ms for a 30k one), far below a training
# step. Shuffle is what matters (gzip alone: 1.4x). One chunk per dataset: a pair is always read
# whole, and 4096-row chunks cost 3-10% in size and read time.
DEFAULT_COMPRESSION = Compression("gzip", 4, shuffle=True, chunk_rows=None)


def parse_compression(text: str) -> Compression:
    """"none", "lzf", "gzip" or "gzipN" (level 1-9), each optionally "+shuffle"."""
    codec, _, extra = text.strip().lower().partition("+")
    if extra not in ("", "shuffle"):
        raise ValueError(f"compression {text!r}: only '+shuffle' may follow the codec")
    shuffle = extra == "shuffle"
    if codec == "none":
        return Compression(None, None, shuffle)
    if codec == "lzf":
        return Compression("lzf", None, shuffle)
    level = re.fullmatch(r"gzip([1-9]?)", codec)
    if level:
        return Compression("gzip", int(level.group(1) or 4), shuffle)
    raise ValueError(f"compression {text!r}: expected none, lzf, gzip or gzip1..gzip9, optionally +shuffle")
