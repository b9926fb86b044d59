"""File formats of the field, read and written by one module each.

* :mod:`hybrid.formats.storage`: OpenSim's Storage text format (``.sto``,
  ``.mot``) and plain CSV time tables;
* :mod:`hybrid.formats.gltf`: glTF 2.0 binary (``.glb``) with morph-target and
  node animation, for Blender.
"""
