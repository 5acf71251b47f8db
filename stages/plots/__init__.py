"""Static SVG figures for the HTML report: pure functions from numbers to markup, no network.

Modules:
- `dvc_template`: Build an offline `dvc plots show --html-template`: vega, vega-lite and vega-embed
  inlined.
- `scatter3d`: Actual vs predicted 3D end-points: a static SVG projection that inline JS makes
  rotatable.
- `svg`: Line charts and heatmaps as inline SVG strings with deterministic number formatting.
- `timeline`: Charts over one time axis as inline SVG: line charts with breaks, and rows of coloured
  spans.
"""

__all__ = [
    "dvc_template", "scatter3d", "svg", "timeline",
]
