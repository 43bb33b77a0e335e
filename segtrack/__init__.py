"""segtrack: segmentation-based multi-object tracking for road scenes.

Layers of the data flow, one sub-package each:

- ``segtrack.data``: KITTI MOTS / MOTSChallenge formats, validation, the window dataset.
- ``segtrack.synth``: built-in datasets (procedural video, replay of real annotations).
- ``segtrack.models``: the network (ResNet+PONO, temporal modules, Mask R-CNN heads).
- ``segtrack.training``: the Lightning wrappers (training only).
- ``segtrack.tracking``: the tracker (NumPy/SciPy, no torch).
- ``segtrack.metrics``: MOTS evaluation (CLEAR-MOTS, HOTA, IDF1).
- ``segtrack.inference``: streaming inference on videos and image folders.
- ``segtrack.deploy``: TorchScript export and the standalone runner.
"""

__version__ = "0.1.0"
