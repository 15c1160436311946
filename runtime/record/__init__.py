"""Run records: the folder of a run, its signal log and summary (floor 2: stdlib and yaml).

``runtime.record.signals``  ``SignalWriter`` (``signals.npy.xz``, loop-path ``put``, writer
                            thread), ``Summary`` / ``write_json_atomic`` (``summary.json``)
``runtime.record.reader``   numpy readers of the signal log (not for the real-time daemon)
``runtime.record.dirs``     ``RecordDir``: the record folder, ``config.yaml``, segments,
                            retention by total size

The CAN log is written by :mod:`drivers.canlog` (python-can lives in drivers/);
a record holds it as ``can.blf`` (or ``.asc``/``.log``/``.csv``).
"""
