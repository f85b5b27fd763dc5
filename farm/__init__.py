"""Farm batches: the headless batch (``batch.py``) split into chunks that a render farm runs as tasks.

Standard library only (no bpy, no numpy): it runs on a cluster's submit host and on every worker with any
Python 3.9+, and drives the batch as a subprocess per chunk. Entry point: ``python3 farm/ ...`` or
``tools/charphoto farm ...``; see ``farm.cli``.

Everything lives under the output folder the user chose (a shared file system, same paths on every node):
``OUT/<photo stem>/`` are the batch's own results, ``OUT/.farm/`` the manifest, job files, per-task logs and
task states, ``OUT/summary.csv`` / ``summary.json`` what ``farm collect`` writes.
"""
