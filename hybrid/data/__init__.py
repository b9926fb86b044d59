"""The files shipped inside the package, found the same way in an editable
install, a non-editable one and a wheel (``importlib.resources``):

* ``phantom_labels.h5``, ``phantom_tissues.json``: the drawn phantom
  (:mod:`hybrid.anatomy.phantom`);
* ``myoleg_labels.h5``, ``myoleg_tissues.json``: the MyoLeg-based phantom
  (:mod:`hybrid.anatomy.myoleg`; the shipped scenes' anatomy);
* ``leg.xml``: the MJCF skeleton at MyoLeg's joint centres and axes
  (``python -m mujoco.viewer --mjcf=$(hybrid files leg.xml)``);
* ``scenes/*.toml``: the shipped scenes (:mod:`hybrid.scene`);
* ``motions/``: the ``walk`` scene's recorded trial (OpenSim's
  Gait10dof18musc example, CC BY 3.0): its inverse kinematics and its right
  leg's Computed Muscle Control excitations;
* ``muscle_names.json``: the muscle names of OpenSim's gait2392 and
  Gait10dof18musc families, mapped to ours (:mod:`hybrid.build.excitations`);
* ``NOTICE``: where the MyoLeg-derived files and the gait data come from,
  and their licences.

A file that is missing (a damaged install) is a :class:`MissingPackageFile`
naming it and the reinstall command; nothing is generated in its place
(``scripts/make_phantom.py`` regenerates the phantoms in a source checkout).
"""

from __future__ import annotations

import pathlib
from importlib import resources

#: the main job's scene (the README's first command; the reports' default scene)
MAIN_SCENE = "knee_flexion"
#: the scenes the error-vs-runtime and stability reports sweep by default
REPORT_SCENES = ("single_muscle", MAIN_SCENE)

#: every file a run may read, with what it is (``hybrid files`` lists them)
FILES = {
    "phantom_labels.h5": "the drawn phantom's label volume",
    "phantom_tissues.json": "the drawn phantom's tissue table",
    "myoleg_labels.h5": "the MyoLeg-based phantom's label volume",
    "myoleg_tissues.json": "the MyoLeg-based phantom's tissue table",
    "myoleg_bones.h5": "MyoLeg's bone meshes in the MyoLeg-based phantom's frame (drawn)",
    "leg.xml": "the MJCF skeleton (MuJoCo)",
    "muscle_names.json": "OpenSim model families' muscle names, mapped to ours",
    "motions/gait10dof18musc_walk_IK.mot": "the walk scene's kinematics (OpenSim's "
                                           "Gait10dof18musc trial, CC BY 3.0)",
    "motions/gait10dof18musc_walk_controls_r.sto": "the walk scene's excitations (that "
                                                   "trial's CMC controls, right leg)",
    "NOTICE": "the MyoLeg-derived files' and the gait data's origin and licences",
}

REINSTALL = ("python -m pip install --force-reinstall --no-deps WHEEL_OR_CHECKOUT (the "
             "wheel or source folder hybrid was installed from)")


class MissingPackageFile(ValueError):
    """A file the package ships is not where it was installed."""


def root() -> pathlib.Path:
    """The installed folder of the package's files (a folder on disk: an
    editable install, a non-editable one or an unpacked wheel; a zipped
    install, whose files HDF5 and MuJoCo cannot open, is refused)."""
    root = resources.files(__name__)
    if not isinstance(root, pathlib.Path):
        raise MissingPackageFile(f"hybrid's files are inside an archive ({root}); install it "
                                 f"as files: {REINSTALL}")
    return root


def path(name: str) -> pathlib.Path:
    """The installed file ``name`` (a name of :data:`FILES`, or
    ``scenes/NAME.toml``), or :class:`MissingPackageFile`."""
    if name not in FILES and not (name.startswith("scenes/") and name.endswith(".toml")):
        raise ValueError(f"{name!r} is not a file of the package; its files: "
                         f"{', '.join(FILES)} and scenes/NAME.toml")
    p = root() / name
    if not p.is_file():
        raise MissingPackageFile(
            f"the package file hybrid/data/{name} is missing from {root()} "
            f"(a damaged install): reinstall with {REINSTALL}")
    return p


def scene_dir() -> pathlib.Path:
    """The folder of the shipped scenes."""
    d = root() / "scenes"
    if not d.is_dir():
        raise MissingPackageFile(f"the package folder hybrid/data/scenes is missing from "
                                 f"{root()} (a damaged install): reinstall with {REINSTALL}")
    return d


def shipped() -> list[str]:
    """Every file a shipped scene may read, relative to this package
    (:data:`FILES` and the scenes), for the install checks."""
    return sorted(FILES) + [f"scenes/{p.name}" for p in sorted(scene_dir().glob("*.toml"))]
