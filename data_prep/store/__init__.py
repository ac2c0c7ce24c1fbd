"""The HDF5 pair store, schema version 1 (docs/DESIGN.md "HDF5 pair store").

``PairWriter`` writes pairs through a temporary file and resumes after an interruption,
``PairStore`` reads them (lazily; safe in DataLoader workers), ``check_store`` validates a file.
"""

from data_prep.store.check import CheckReport, Stats, check_store
from data_prep.store.compression import DEFAULT_COMPRESSION, NO_COMPRESSION, Compression, parse_compression
from data_prep.store.reader import PairStore, open_pair_file
from data_prep.store.schema import ROTATION_TOL, SCHEMA, SCHEMA_VERSION, PairRecord
from data_prep.store.writer import PairWriter, partial_path

__all__ = [
    "SCHEMA", "SCHEMA_VERSION", "ROTATION_TOL", "PairRecord", "PairWriter", "PairStore", "check_store",
    "CheckReport", "Stats", "Compression", "DEFAULT_COMPRESSION", "NO_COMPRESSION", "parse_compression", "open_pair_file",
    "partial_path",
]
