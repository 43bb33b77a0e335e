"""Built-in datasets written in the KITTI MOTS layout: procedural video and replay of real annotations.

- :func:`generate_procedural`: textured car/pedestrian sprites over a road-like scene (the demo's data).
- :func:`render_replay`: frames rendered for real KITTI MOTS annotations, at any scale.
- :func:`write_preview`: a contact sheet of frames with masks, ids and classes drawn.
"""

from segtrack.synth.preview import write_preview
from segtrack.synth.procedural import ProceduralOptions, generate_procedural
from segtrack.synth.replay import render_replay

__all__ = ["ProceduralOptions", "generate_procedural", "render_replay", "write_preview"]
