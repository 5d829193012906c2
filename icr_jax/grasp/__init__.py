"""The grasp on the host: contact models and their primitive wrenches, task wrench
spaces, the grasp wrench space (Qhull) and its search zones, the preparation of one grasp, and
the samplers that find force-closure grasps.

Modules: ``_contact``, ``_wrenches``, ``_tws``, ``_task`` (object and Minkowski TWS), ``_gws``,
``_zones``, ``_prepare`` (checks and the host preparation of one grasp), ``_sampling``
(random force-closure grasps).
"""
from icr_jax.grasp._contact import ContactModel, Frictional, Frictionless, SoftFinger
from icr_jax.grasp._gws import GraspWrenchSpace, grasp_wrench_space
from icr_jax.grasp._sampling import random_grasps
from icr_jax.grasp._task import best_containing_grasp, hull_vertices, minkowski_tws, ows_tws
from icr_jax.grasp._tws import DiscreteTWS, InsphereTWS, SphereTWS, TaskWrenchSpace
from icr_jax.grasp._wrenches import primitive_wrenches, wrench_table

__all__ = ["ContactModel", "Frictionless", "Frictional", "SoftFinger", "primitive_wrenches", "wrench_table",
           "TaskWrenchSpace", "SphereTWS", "InsphereTWS", "DiscreteTWS", "ows_tws", "minkowski_tws", "best_containing_grasp", "hull_vertices",
           "GraspWrenchSpace", "grasp_wrench_space", "random_grasps"]
