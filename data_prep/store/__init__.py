"""The HDF5 pair store, schema version 1 (docs/DESIGN.md "HDF5 pair store").

:mod:`.schema` the layout and its checks; :mod:`.writer` ``PairWriter``, which writes pairs through a
temporary file and resumes after an interruption; :mod:`.reader` ``PairStore``, which reads them (lazily;
safe in DataLoader workers); :mod:`.check` ``check_store``, which validates a file; :mod:`.compression`
the codecs; :mod:`.output_set` a command's files, replaced whole or not at all.
"""
