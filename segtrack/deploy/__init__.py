"""TorchScript export and the standalone runner.

- :func:`export_checkpoint` / :func:`export_network` (``segtrack export``, options in
  :class:`ExportOptions`): one ``model.pt`` with
  ``torch.jit.script(DeployedSegTrack(net))`` and ``meta.json`` inside.
- :func:`load_exported`, :func:`read_metadata`: read it back without segtrack's model code.
- :func:`export_exported_program` (``segtrack export --format exported-program``): a ``.pt2``
  whose dense part is a ``torch.export`` program; :func:`load_exported_program` reads it.
- ``python -m segtrack.deploy.run_exported --model model.pt --source VIDEO --out DIR``: track a
  video with the exported file and the NumPy tracker.

Names are resolved lazily: importing ``segtrack.deploy`` (as the runner does) never imports
``segtrack.models`` or ``segtrack.training``; only the export functions do.
"""

from __future__ import annotations

from segtrack.utils.lazy import lazy_attributes

__getattr__, __all__ = lazy_attributes(__name__, {
    "segtrack.deploy.deployed_module": ("DeployedSegTrack",),
    "segtrack.deploy.export": ("ExportError", "ExportOptions", "export_checkpoint", "export_network"),
    "segtrack.deploy.metadata": ("ExportFormatError", "read_metadata"),
    "segtrack.deploy.load": ("load_exported",),
    "segtrack.deploy.exported_program": ("ExportedSegTrack", "ProgramOptions", "export_exported_program",
                                         "load_exported_program"),
})
