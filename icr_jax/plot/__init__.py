"""Pictures of regions: ``_render`` (matplotlib PNGs, plotly figures), ``_views`` (cameras)."""
from icr_jax.plot._render import VIEWS, plotly_figure, region_colours, region_views, render_figure, render_png, show

__all__ = ["render_png", "render_figure", "show", "plotly_figure", "VIEWS", "region_colours", "region_views"]
