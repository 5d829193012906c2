"""Results of an ICR computation and their status codes."""
from __future__ import annotations

import dataclasses
import enum
from typing import Any, Optional

import numpy as np

__all__ = ["Status", "ICRResult"]


class Status(enum.IntEnum):
    """Outcome of one grasp (batch mode reports these instead of raising)."""

    OK = 0
    NOT_FORCE_CLOSURE = 1
    HULL_FAILED = 2
    TWS_NOT_CONTAINED = 3
    INVALID_GRASP = 4

    @property
    def label(self) -> str:
        return self.name.lower()


@dataclasses.dataclass(frozen=True, eq=False)
class ICRResult:
    """Independent contact regions of one grasp.

    Attributes:
      regions: tuple of N sorted int64 arrays of vertex ids (the seed included); empty if not OK.
      masks: (N, S) bool region masks.
      sizes: (N,) int region sizes.
      grasp: (N,) int the seed vertex ids.
      status: a :class:`Status`.
      insphere_radius: min_h b_h of the GWS (scaled wrench units); nan if no hull.
      tws_radius: radius of a spherical TWS (nan for a discrete TWS).
      qhull_options: Qhull options that succeeded ("Q0 Qt", "Qx Qt" or "QJ Qt"), "" if none.
      num_facets: H, facets of the GWS.  num_zones: (N,) primitive search zones per finger.
      host_decisions: vertices re-decided on the host in float64.  lp_solves: HiGHS solves among them.
      conditions: every parameter of the computation (JSON-ready).
      timing_s: seconds spent in "hull" (Qhull, eps, zones), "kernel" (jitted tests and growth,
        compile included on a first call), "host" (host re-decisions), "total".
      message: why the status is not OK.
      areas: (N,) region surface areas, mesh units^2 (analysis.region_areas; 0 if empty).
      radii: (N,) shortest edge-path distance from each seed to the nearest vertex outside its
        region, mesh units (analysis.region_radii; inf if the region covers its body, nan if empty).
    """

    regions: tuple
    masks: np.ndarray
    sizes: np.ndarray
    grasp: np.ndarray
    status: Status
    insphere_radius: float
    tws_radius: float
    qhull_options: str
    num_facets: int
    num_zones: np.ndarray
    host_decisions: int
    lp_solves: int
    conditions: dict
    timing_s: dict
    message: str = ""
    gws: Optional[Any] = None
    areas: Optional[np.ndarray] = None
    radii: Optional[np.ndarray] = None

    @property
    def ok(self) -> bool:
        return self.status == Status.OK

    @property
    def force_closure(self) -> bool:
        return bool(self.insphere_radius > 1e-10)

    @property
    def num_points(self) -> int:
        """Total number of ICR points, the sum of the region sizes."""
        return int(np.sum(self.sizes))

    def to_json(self) -> dict:
        """The command line's JSON layout: regions, num_points, conditions, timing_s (+ status)."""
        return {
            "regions": [[int(v) for v in r] for r in self.regions],
            "num_points": self.num_points,
            "sizes": [int(x) for x in self.sizes],
            "status": self.status.label,
            "message": self.message,
            "insphere_radius": _num(self.insphere_radius),
            "tws_radius": _num(self.tws_radius),
            "qhull_options": self.qhull_options,
            "num_facets": int(self.num_facets),
            "num_zones": [int(z) for z in self.num_zones],
            "host_decisions": int(self.host_decisions),
            "lp_solves": int(self.lp_solves),
            "conditions": self.conditions,
            "timing_s": {k: float(v) for k, v in self.timing_s.items()},
            "areas": None if self.areas is None else [_num(x) for x in self.areas],
            "radii": None if self.radii is None else [_num(x) for x in self.radii],
        }


def _num(x):
    x = float(x)
    return None if not np.isfinite(x) else x
