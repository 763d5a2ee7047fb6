"""The one function a batch's Dask tasks call on a worker (``batch.run_dask``).

The scheduler never imports it: a task is ``operator.call(pkgutil.resolve_name(
"kinect_retarget.dask_task:run_take"), job)``, standard-library names and a
dict of plain values, so a plain ``dask scheduler`` runs batches; each worker
resolves the name in its own installation of the package. No bpy here.
"""

from __future__ import annotations

from .batch import dask_bake


def run_take(job: dict) -> dict:
    """Bake one take (``batch.BatchJob`` as a dict) on this worker's persistent Blender; a ``TakeResult`` dict."""
    return dask_bake(job)
