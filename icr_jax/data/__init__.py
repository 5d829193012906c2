"""Bundled data: the paper's cup mesh (from icrcpp, GPL-3.0; see README.md here).

>>> import icr_jax as icr
>>> from icr_jax import data
>>> obj = data.cup()                      # torque origin at the centre of mass
>>> res = icr.compute_icr(obj, data.CUP_GRASP)
"""
from __future__ import annotations

import os
from typing import Optional, Union

import numpy as np

__all__ = ["path", "cup", "CUP_GRASP", "MODELS"]

_HERE = os.path.dirname(os.path.abspath(__file__))

#: Names of the bundled meshes (``path(name)`` gives their file).
MODELS = ("cup.obj",)

#: A default 4-finger grasp on the cup (0-based vertex ids), force closure under
#: ``Frictional(mu=0.5, edges=8)``.  How it was chosen: 3000 random 4-vertex grasps
#: (``numpy.random.default_rng(0).choice(2911, 4, replace=False)``) were ranked by their GWS
#: insphere radius under Frictional(0.5, 8) with the centre of mass as origin; among the 50
#: largest (radii 0.089-0.150), this one has the largest smallest region under the default
#: conditions (primitive test, InsphereTWS(0.75), connected growth: sizes 11, 17, 14, 10),
#: so every finger's region is visible in a picture.  Its insphere radius is 0.128
#: (rank 8 of 3000).  All four fingers touch the outer wall of the cup's body, two on each
#: side of the handle's plane (y < 0: 573, 916; y > 0: 1152, 1551).
CUP_GRASP = (573, 916, 1152, 1551)


def path(name: str = "cup.obj") -> str:
    """Absolute path of a bundled file (e.g. ``path("cup.obj")``)."""
    p = os.path.join(_HERE, name)
    if os.path.basename(name) != name or not os.path.isfile(p):
        raise FileNotFoundError(f"no bundled file {name!r}; available: {', '.join(MODELS)}")
    return p


def cup(center: Optional[Union[str, np.ndarray]] = "mass"):
    """The paper's cup (2911 vertices, 5822 faces, metres, inward normals) as a GraspObject.

    Args:
      center: torque origin, as for :func:`icr_jax.load_object`: ``"mass"`` (default, as in the
        paper), ``"centroid"``, ``None``/``"file"`` (the file's origin, as icrcpp) or a point.
    """
    from icr_jax.mesh import load_object

    return load_object(path("cup.obj"), center=center)
